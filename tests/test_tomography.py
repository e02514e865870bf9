"""facetize.tomography: projector, gradient, priors, MAP reconstruction, voxel baseline, CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from facetize.errors import InputError
from facetize.tomography import (
    THESIS_ANGLES,
    Geometry,
    View,
    box_mesh,
    data_term,
    project,
    thesis_geometry,
)
from facetize.tomography.gradient import projection_jacobian_column, rays_admissible
from facetize.tomography.init import ellipsoid_of_projections, projection_moments
from facetize.tomography.io import read_views, write_views
from facetize.tomography.map import admissible, reconstruct
from facetize.tomography.mesh import (
    hausdorff,
    icosphere,
    occupancy,
    prism_mesh,
    surface_distance,
    volume,
)
from facetize.tomography.planar import (
    arrangement_cells,
    constrained_gradient,
    constrained_vertices,
    fit_cells,
    planar_solid,
    vertex_flats,
)
from facetize.tomography.prior import smooth_prior, solid_angles
from facetize.tomography.projector import view_hits, views_hits
from facetize.tomography.synthetic import (
    L_OUTLINE,
    add_noise,
    blob,
    face_planes,
    machined_part,
    match_faces,
)
from facetize.tomography.voxel import reconstruct_voxels, system_matrix

# ------------------------------------------------------------------ references


def convex_chords(vertices, triangles, view: View) -> np.ndarray:
    """Chord of a convex mesh per pixel by the slab method (Cyrus-Beck, thesis Table IV.3)."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    offset = np.einsum("ij,ij->i", normal, a)
    centres = view.pixel_centres().reshape(-1, 2)
    start = np.outer(centres[:, 0], view.u) + np.outer(centres[:, 1], view.v)
    speed = normal @ view.direction  # > 0: exit face
    reach = (offset[None, :] - start @ normal.T) / np.where(speed == 0, 1, speed)[None, :]
    t_min = np.max(np.where(speed < 0, reach, -np.inf), axis=1)
    t_max = np.min(np.where(speed > 0, reach, np.inf), axis=1)
    parallel_out = np.any((speed == 0)[None, :] & (start @ normal.T > offset[None, :]), axis=1)
    chord = np.maximum(t_max - t_min, 0.0)
    chord[parallel_out] = 0.0
    return chord.reshape(view.size)


def regular_tetrahedron(edge: float) -> tuple[np.ndarray, np.ndarray]:
    """Regular tetrahedron with its base in z = 0 (centroid at the origin), apex up."""
    r = edge / np.sqrt(3)
    base = [(r * np.cos(t), r * np.sin(t), 0.0) for t in (0, 2 * np.pi / 3, 4 * np.pi / 3)]
    apex = (0.0, 0.0, edge * np.sqrt(2 / 3))
    vertices = np.array([*base, apex])
    triangles = np.array([(0, 2, 1), (0, 1, 3), (1, 2, 3), (2, 0, 3)])
    return vertices, triangles


def directions() -> list[tuple[float, float, float]]:
    return [(0, 0, 1), (1, 0, 0), (0, -1, 0), (1, 1, 1), (1, -2, 0.5), (-0.3, 0.7, -0.2)]


# ------------------------------------------------------------------ projector


def test_sphere_chords_match_the_closed_form() -> None:
    r = 0.4
    vertices, triangles = icosphere(5)
    view = View.from_direction((0.3, -0.5, 0.8), origin=(0, 0), pitch=0.021, size=41)
    view = View(view.direction, view.u, view.v, view.centred((0, 0, 0)), view.pitch, view.size)
    p = project(vertices * r, triangles, Geometry((view,)))[0]
    rho = np.linalg.norm(view.pixel_centres(), axis=-1)
    exact = 2 * np.sqrt(np.maximum(r**2 - rho**2, 0))
    # Inscribed polyhedron: chords are short by at most twice the sagitta inside 0.9 r.
    sagitta = r * (1 - np.cos(np.pi / 5 / 2**5))
    inner = rho < 0.9 * r
    assert np.all(np.abs(p - exact)[inner] < 6 * sagitta)
    assert np.all(p[rho > r] == 0)
    assert np.max(np.abs(p - exact)) < 0.05 * r


@pytest.mark.parametrize("direction", directions())
def test_cube_and_tetrahedron_match_the_slab_method(direction) -> None:
    rng = np.random.default_rng(3)
    for vertices, triangles in (
        box_mesh((0.1, 0.2, 0.15), (0.9, 0.7, 0.8)),
        regular_tetrahedron(0.9),
    ):
        view = View.from_direction(direction, origin=(0, 0), pitch=0.0371, size=48)
        centre = vertices.mean(axis=0) + rng.normal(0, 0.01, 3)
        view = View(view.direction, view.u, view.v, view.centred(centre), view.pitch, view.size)
        p = project(vertices, triangles, Geometry((view,)))[0]
        np.testing.assert_allclose(p, convex_chords(vertices, triangles, view), atol=1e-12)
        assert p.max() > 0.3


def test_cube_along_axis_and_diagonal() -> None:
    vertices, triangles = box_mesh((0, 0, 0), (1, 1, 1))
    # Along z, pixel centres exactly on the cube's edges and corners (singular rays).
    axis = View.from_direction((0, 0, 1), origin=(-1.0, -1.0), pitch=0.25, size=5)
    p = project(vertices, triangles, Geometry((axis,)))[0]
    assert set(np.unique(p)) <= {0.0, 1.0}
    assert p[1:4, 1:4].sum() == 9  # interior centres
    # Half-open rule: of the two boundary rows and columns exactly one is in.
    assert p.sum() == 16
    # Along the diagonal: peak sqrt(3) at the centre, hexagonal shadow of area sqrt(3).
    diagonal = View.from_direction((1, 1, 1), origin=(0, 0), pitch=0.01, size=201)
    diagonal = View(
        diagonal.direction,
        diagonal.u,
        diagonal.v,
        diagonal.centred((0.5, 0.5, 0.5)),
        diagonal.pitch,
        diagonal.size,
    )
    q = project(vertices, triangles, Geometry((diagonal,)))[0]
    assert q[100, 100] == pytest.approx(np.sqrt(3), abs=1e-12)
    assert np.count_nonzero(q) * 1e-4 == pytest.approx(np.sqrt(3), rel=0.01)
    assert q.sum() * 1e-4 == pytest.approx(1.0, rel=1e-3)  # mass = volume


def test_tetrahedron_along_its_altitude_peaks_at_a_sqrt_two_thirds() -> None:
    edge = 0.8
    vertices, triangles = regular_tetrahedron(edge)
    view = View.from_direction((0, 0, -1), origin=(0, 0), pitch=0.01, size=101)
    view = View(view.direction, view.u, view.v, view.centred((0, 0, 0)), view.pitch, view.size)
    p = project(vertices, triangles, Geometry((view,)))[0]
    assert p[50, 50] == pytest.approx(edge * np.sqrt(2 / 3), abs=1e-12)
    # Support: the base triangle (area sqrt(3)/4 a^2); mass = volume a^3 / (6 sqrt 2).
    assert np.count_nonzero(p) * 1e-4 == pytest.approx(np.sqrt(3) / 4 * edge**2, rel=0.02)
    assert p.sum() * 1e-4 == pytest.approx(edge**3 / (6 * np.sqrt(2)), rel=0.005)


def test_singular_rays_split_shared_faces_consistently() -> None:
    # Two boxes sharing the face x = 1, pixel centres on it, on edges and on corners.
    left, tl = box_mesh((0, 0, 0), (1, 1, 1))
    right, tr = box_mesh((1, 0, 0), (2, 1, 1))
    union, tu = box_mesh((0, 0, 0), (2, 1, 1))
    views = [
        View.from_direction(d, origin=(-3, -3), pitch=0.25, size=25)
        for d in [(0, 0, 1), (0, 1, 0), (0, 0, -1)]
    ]
    geometry = Geometry(tuple(views))
    both = project(left, tl, geometry) + project(right, tr, geometry)
    np.testing.assert_array_equal(both, project(union, tu, geometry))
    assert admissible(union, tu, geometry)


def test_against_scikit_image_radon() -> None:
    """An extruded L seen across its axis is the radon transform of its cross-section."""
    from skimage.draw import polygon
    from skimage.transform import radon

    scale = 1 / 50
    outline = np.array(L_OUTLINE, dtype=float) * scale - 0.4  # inside [-0.4, 0.4]^2
    vertices, triangles = prism_mesh(outline, 0.5, kernel=3)
    n = 800  # the reference image: 800^2 pixels over [-1, 1]^2
    image = np.zeros((n, n))
    rows, cols = polygon((1 - outline[:, 1]) * n / 2, (outline[:, 0] + 1) * n / 2, (n, n))
    image[rows, cols] = 1
    for degrees in (0.0, 30.0, 75.0, 120.0):
        theta = np.radians(degrees)
        # phi = pi/2: the rays lie in z = const and u = +z, v = (sin theta, -cos theta, 0).
        # (origin off the L's edges: no ray runs exactly along a face).
        view = View.from_angles(
            theta, np.pi / 2, origin=(0.25, -0.893), pitch=(0.1, 0.02), size=(1, 91)
        )
        p = project(vertices, triangles, Geometry((view,)))[0, 0]
        # skimage's angle theta' projects onto x cos theta' + y sin theta' = v . (x, y).
        sinogram = radon(image, theta=[degrees - 90.0], circle=False)[:, 0] * (2 / n)
        offsets = (np.arange(len(sinogram)) - len(sinogram) // 2) * (2 / n)
        reference = np.interp(view.origin[1] + 0.02 * np.arange(91), offsets, sinogram)
        assert np.max(np.abs(p - reference)) < 0.02, degrees


def test_voxel_projector_agrees_with_the_mesh_projector() -> None:
    geometry = thesis_geometry(24)
    matrix = system_matrix(geometry, (0.25, 0.125, 0.25), 1 / 16, (8, 12, 6))
    vertices, triangles = box_mesh((0.25, 0.125, 0.25), (0.75, 0.875, 0.625))
    np.testing.assert_allclose(
        matrix @ np.ones(matrix.shape[1]),
        project(vertices, triangles, geometry).ravel(),
        atol=1e-12,
    )


def test_occupancy_counts_the_voxel_centres_inside() -> None:
    vertices, triangles = box_mesh((0.1, 0.1, 0.1), (0.9, 0.9, 0.6))
    grid = occupancy(vertices, triangles, (0, 0, 0), 0.1, (10, 10, 10))
    assert grid.sum() == 8 * 8 * 5 and grid[1:9, 1:9, 1:6].all()
    sphere, tri = icosphere(3)
    ball = occupancy(0.5 + 0.4 * sphere, tri, (0, 0, 0), 1 / 64, (64, 64, 64))
    assert ball.sum() / 64**3 == pytest.approx(volume(0.5 + 0.4 * sphere, tri), rel=0.01)


# ------------------------------------------------------------------ gradient and priors


def perturbed_sphere(subdivisions: int = 2, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    vertices, triangles = icosphere(subdivisions)
    rng = np.random.default_rng(seed)
    return 0.5 + vertices * (0.3 + 0.03 * rng.random((len(vertices), 1))), triangles


def test_data_gradient_matches_finite_differences() -> None:
    geometry = thesis_geometry(32)
    vertices, triangles = perturbed_sphere()
    data = project(vertices * 1.04 - 0.02, triangles, geometry)
    _, gradient, _ = data_term(vertices, triangles, geometry, data)
    rng = np.random.default_rng(0)
    h = 1e-7
    for i in rng.choice(len(vertices), 8, replace=False):
        for axis in range(3):
            step = np.zeros_like(vertices)
            step[i, axis] = h
            plus = data_term(vertices + step, triangles, geometry, data)[0]
            minus = data_term(vertices - step, triangles, geometry, data)[0]
            fd = (plus - minus) / (2 * h)
            assert gradient[i, axis] == pytest.approx(fd, rel=1e-5, abs=1e-6)


def test_projection_jacobian_invariants() -> None:
    geometry = thesis_geometry(24)
    vertices, triangles = perturbed_sphere(1)
    # Moving every vertex along a view's rays changes nothing in that view.
    for k, view in enumerate(geometry.views[:3]):
        total = sum(
            view.direction[axis]
            * projection_jacobian_column(vertices, triangles, geometry, i, axis)[k]
            for i in range(0, len(vertices))
            for axis in range(3)
        )
        assert np.max(np.abs(total)) < 1e-9


def test_solid_angle_prior() -> None:
    vertices, triangles = box_mesh((0, 0, 0), (2, 1, 3))
    corner = np.mod(solid_angles(vertices, triangles), 4 * np.pi)
    np.testing.assert_allclose(np.minimum(corner, 4 * np.pi - corner), np.pi / 2)
    value, _ = smooth_prior(vertices, triangles)
    assert value == pytest.approx(8 * (1 + np.cos(np.pi / 4)) ** 2)
    # A flat vertex costs nothing: an octahedron's equator vertex pushed into a plane.
    sphere, tri = perturbed_sphere(1)
    value, gradient = smooth_prior(sphere, tri)
    h = 1e-6
    for i in (0, 5, 17):
        for axis in range(3):
            step = np.zeros_like(sphere)
            step[i, axis] = h
            fd = (smooth_prior(sphere + step, tri)[0] - smooth_prior(sphere - step, tri)[0]) / (
                2 * h
            )
            assert gradient[i, axis] == pytest.approx(fd, rel=1e-5, abs=1e-7)
    # Similarity invariance: no net force, no net torque.
    np.testing.assert_allclose(gradient.sum(axis=0), 0, atol=1e-10)
    np.testing.assert_allclose(np.cross(sphere - 0.5, gradient).sum(axis=0), 0, atol=1e-10)
    np.testing.assert_allclose(smooth_prior(3 * sphere + 1, tri)[0], value)


def test_admissibility_catches_a_fold() -> None:
    geometry = thesis_geometry(32)
    vertices, triangles = perturbed_sphere()
    assert admissible(vertices, triangles, geometry)
    folded = vertices.copy()
    folded[0] = 0.5 + 2.0 * (0.5 - folded[0])  # pushed through the opposite side
    assert not admissible(folded, triangles, geometry)


# ------------------------------------------------------------------ initialisation


def test_moments_give_the_ellipsoid() -> None:
    geometry = thesis_geometry(64)
    sphere, triangles = icosphere(4)
    rotation = np.linalg.qr(np.random.default_rng(2).normal(size=(3, 3)))[0]
    radii = np.array([0.15, 0.25, 0.35])
    vertices = 0.5 + (sphere * radii) @ rotation.T
    data = project(vertices, triangles, geometry)
    mass, centroid, _ = projection_moments(data, geometry)
    assert mass == pytest.approx(volume(vertices, triangles), rel=0.005)
    np.testing.assert_allclose(centroid, vertices.mean(axis=0), atol=1e-3)
    ellipsoid = ellipsoid_of_projections(data, geometry)
    np.testing.assert_allclose(ellipsoid.radii, radii, rtol=0.02)
    alignment = np.abs(ellipsoid.axes.T @ rotation)
    np.testing.assert_allclose(alignment, np.eye(3), atol=0.05)


# ------------------------------------------------------------------ reconstruction


def l1_and_hausdorff(result, truth) -> tuple[int, int, int, float]:
    lower, pitch, shape = (0, 0, 0), 1 / 64, (64, 64, 64)
    reference = occupancy(*truth, lower, pitch, shape)
    initial = occupancy(result.initial, result.triangles, lower, pitch, shape)
    final = occupancy(result.vertices, result.triangles, lower, pitch, shape)
    distance = hausdorff((result.vertices, result.triangles), truth, 2000)
    return (
        int(reference.sum()),
        int((initial ^ reference).sum()),
        int((final ^ reference).sum()),
        distance,
    )


def test_map_reconstruction_of_a_polyhedron_in_the_thesis_setting() -> None:
    geometry = thesis_geometry(64)
    truth = blob()
    data = add_noise(project(*truth, geometry), 10.0, seed=4)
    result = reconstruct(data, geometry, lam=1.0, iterations=30)
    size, initial, final, distance = l1_and_hausdorff(result, truth)
    assert result.history[-1] < result.history[0]
    assert final < 0.7 * initial
    assert final < 0.05 * size
    assert distance < 1.5 * geometry.views[0].pitch[0]
    assert admissible(result.vertices, result.triangles, geometry)
    assert result.seconds < 20


def test_gradient_method_also_descends() -> None:
    geometry = thesis_geometry(32)
    truth = blob()
    data = project(*truth, geometry)
    result = reconstruct(data, geometry, lam=0.5, iterations=8, method="gradient", degree=1)
    assert all(b <= a for a, b in zip(result.history, result.history[1:]))
    assert result.history[-1] < 0.8 * result.history[0]


def test_planar_prior_finds_the_faces_of_a_machined_part() -> None:
    geometry = thesis_geometry(64)
    truth = machined_part()
    data = add_noise(project(*truth, geometry), 10.0, seed=0)
    result = reconstruct(data, geometry, prior="planar")
    a, b, c = (truth[0][truth[1][:, k]] for k in range(3))
    normals = np.cross(b - a, c - a)
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    faces = np.unique(np.round(np.c_[normals, -np.einsum("ij,ij->i", normals, a)], 9), axis=0)
    assert len(faces) == 8
    # The strict rule (the segmentation issue's): every face has a plane within 2
    # degrees and 1.5 pixels, checked here directly on the planes...
    pixel = geometry.views[0].pitch[0]
    for face in faces:
        angle = np.degrees(np.arccos(np.clip(result.planes[:, :3] @ face[:3], -1, 1)))
        offset = np.abs(result.planes[:, 3] - face[3]) / pixel
        assert np.any((angle < 2) & (offset < 1.5)), (face, result.planes)
    # ... and with most of each face's area on the mesh's triangles on that plane.
    strict = match_faces(result.planes, result.vertices, result.triangles, truth, pixel)
    assert strict["matched"].all(), strict
    assert np.all(strict["area"] > 0.9)
    assert len(result.planes) <= 10
    # The vertices lie on the part's surface, most within half a pixel.
    assert np.median(surface_distance(result.vertices, *truth)) < 0.5 * pixel
    # The planar solid (the cells of the planes' arrangement) is close to the part.
    cells = planar_solid(
        result.vertices, result.triangles, result.planes, grid=((0, 0, 0), 1 / 64, (64,) * 3)
    )
    reference = occupancy(*truth, (0, 0, 0), 1 / 64, (64, 64, 64))
    assert (cells.occupancy ^ reference).sum() < 0.08 * reference.sum()
    # ... and closer than the smooth prior's reconstruction (which rounds the edges).
    smooth = reconstruct(data, geometry, prior="smooth")
    rounded = occupancy(smooth.vertices, smooth.triangles, (0, 0, 0), 1 / 64, (64, 64, 64))
    assert (cells.occupancy ^ reference).sum() < 0.7 * (rounded ^ reference).sum()


def test_voxel_baseline_stays_in_the_box_and_fits() -> None:
    geometry = thesis_geometry(24)
    vertices, triangles = box_mesh((0.25, 0.25, 1 / 3), (0.75, 7 / 12, 5 / 6))  # on the grid
    data = add_noise(project(vertices, triangles, geometry), 20.0)
    result = reconstruct_voxels(data, geometry, resolution=12, iterations=60)
    assert result.values.min() >= 0 and result.values.max() <= 1
    reference = occupancy(vertices, triangles, (0, 0, 0), 1 / 12, (12, 12, 12))
    assert reference.sum() == 6 * 4 * 6
    assert (result.occupancy() ^ reference).sum() <= 0.1 * reference.sum()
    free = reconstruct_voxels(data, geometry, resolution=12, iterations=60, lam=0.0, mu=0.0)

    def roughness(values: np.ndarray) -> float:
        return sum(float(np.abs(np.diff(values, axis=a)).sum()) for a in range(3))

    assert roughness(result.values) < roughness(free.values)  # the Huber prior smooths


# ------------------------------------------------------------------ files and CLI


@pytest.fixture(scope="module")
def views_json(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("views")
    geometry = thesis_geometry(32)
    data = add_noise(project(*machined_part(), geometry), 20.0)
    return write_views(folder / "VIEWS.json", data, geometry)


def test_views_round_trip(views_json: Path) -> None:
    radiographs = read_views(views_json)
    geometry = thesis_geometry(32)
    assert radiographs.data.shape == (9, 32, 32)
    for read, original in zip(radiographs.geometry.views, geometry.views):
        np.testing.assert_allclose(read.direction, original.direction, atol=1e-12)
        np.testing.assert_allclose(read.u, original.u, atol=1e-12)
        np.testing.assert_allclose(read.origin, original.origin, atol=1e-12)


def test_views_with_angles_and_tiff(tmp_path: Path) -> None:
    tifffile = pytest.importorskip("tifffile")
    geometry = thesis_geometry(16)
    data = project(*box_mesh((0.3, 0.3, 0.3), (0.7, 0.7, 0.7)), geometry)
    views = []
    for k, (theta, phi) in enumerate([(45, 54.7356103172), (0, 0)]):
        tifffile.imwrite(tmp_path / f"v{k}.tif", data[[0, 8][k]].astype(np.float32))
        views.append({"image": f"v{k}.tif", "theta": theta, "phi": phi})
    spec = {"pitch": geometry.views[0].pitch[0], "centre": [0.5, 0.5, 0.5], "views": views}
    (tmp_path / "VIEWS.json").write_text(json.dumps(spec))
    radiographs = read_views(tmp_path / "VIEWS.json")
    np.testing.assert_allclose(radiographs.geometry.views[0].u, geometry.views[0].u, atol=1e-9)
    np.testing.assert_allclose(radiographs.data[1], data[8], rtol=1e-6)


def facetize(*args: object) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "facetize.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_cli_writes_a_step_file(views_json: Path, tmp_path: Path) -> None:
    out = tmp_path / "part.step"
    report = tmp_path / "report.json"
    run = facetize(
        "radiographs",
        views_json,
        "-o",
        out,
        "--report",
        report,
        "--iterations",
        "15",
        "--resolution",
        "32",
        "--quiet",
    )
    assert run.returncode == 0, run.stderr
    assert out.stat().st_size > 0
    info = json.loads(report.read_text())["radiographs"]
    assert info["views"] == 9 and info["prior"] == "planar" and info["planes"] >= 4


def bad_views(folder: Path, kind: str) -> Path:
    image = np.ones((8, 8))
    np.save(folder / "a.npy", image)
    views = [
        {"image": "a.npy", "theta": 0, "phi": 90},
        {"image": "b.npy", "theta": 90, "phi": 90},
    ]
    spec: object = {"pitch": 0.1, "centre": [0, 0, 0], "views": views}
    if kind == "missing image":
        pass
    elif kind == "wrong shape":
        np.save(folder / "b.npy", np.ones((8, 9)))
    elif kind == "nan":
        np.save(folder / "b.npy", np.full((8, 8), np.nan))
    elif kind == "no direction":
        np.save(folder / "b.npy", image)
        del views[1]["theta"]
    elif kind == "no pitch":
        np.save(folder / "b.npy", image)
        del spec["pitch"]  # type: ignore[attr-defined]
    elif kind == "empty":
        np.save(folder / "b.npy", np.zeros((8, 8)))
    path = folder / "VIEWS.json"
    if kind == "bad json":
        path.write_text("{views: [")
    else:
        path.write_text(json.dumps(spec))
    return path


@pytest.mark.parametrize(
    ("kind", "name", "fragment"),
    [
        ("missing image", "b.npy", "no such image"),
        ("wrong shape", "b.npy", "same size"),
        ("nan", "b.npy", "NaN"),
        ("bad json", "VIEWS.json", "not valid JSON"),
        ("no direction", "VIEWS.json", "'theta' and 'phi'"),
        ("no pitch", "VIEWS.json", "pitch"),
        ("empty", "b.npy", "empty"),
    ],
)
def test_cli_bad_input(tmp_path: Path, kind: str, name: str, fragment: str) -> None:
    source = tmp_path / "in"
    source.mkdir()
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    path = bad_views(source, kind)
    run = facetize("radiographs", path, "-o", out_dir / "x.step")
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("facetize: error: "), run.stderr
    assert name in lines[0] and fragment in lines[0], lines[0]
    assert list(out_dir.iterdir()) == []


def test_cli_bad_options(views_json: Path, tmp_path: Path) -> None:
    for args, fragment in (
        (["--iterations", "zero"], "--iterations"),
        (["--lambda", "-1"], "--lambda"),
        (["--prior", "round"], "invalid choice"),
    ):
        run = facetize("radiographs", views_json, "-o", tmp_path / "x.step", *args)
        assert run.returncode == 2 and fragment in run.stderr, run.stderr
        assert len(run.stderr.strip().splitlines()) == 1
    run = facetize("radiographs", tmp_path / "none.json", "-o", tmp_path / "x.step")
    assert run.returncode == 2 and "none.json: no such file" in run.stderr
    run = facetize("radiographs", views_json, "-o", tmp_path / "x.xyz")
    assert run.returncode == 2 and "unknown output extension" in run.stderr
    assert not any(tmp_path.iterdir())


def test_docstring_examples() -> None:
    import doctest
    import importlib

    module = importlib.import_module("facetize.tomography.projector")
    failures, tried = doctest.testmod(module)
    assert tried > 0 and failures == 0


# ------------------------------------------------------------------ batched projector


def reference_admissible(hits) -> bool:
    """The rule of `rays_admissible`, by sorting every ray's crossings (the old way)."""
    order = np.lexsort((hits.depth, hits.pixel))
    pixel, step = hits.pixel[order], -hits.sign[order]
    for ray in np.unique(pixel):
        winding = np.cumsum(step[pixel == ray])
        if np.any((winding < -0.5) | (winding > 1.5)) or abs(winding[-1]) > 0.5:
            return False
    return True


def test_all_views_at_once_match_view_by_view() -> None:
    geometry = thesis_geometry(32)
    vertices, triangles = perturbed_sphere()
    both = views_hits(vertices, triangles, geometry.views)
    size = 32 * 32
    for k, view in enumerate(geometry.views):
        one = view_hits(vertices, triangles, view)
        mine = (both.pixel >= k * size) & (both.pixel < (k + 1) * size)
        a = np.lexsort((one.triangle, one.pixel))
        b = np.lexsort((both.triangle[mine], both.pixel[mine]))
        np.testing.assert_array_equal(one.pixel[a], both.pixel[mine][b] - k * size)
        np.testing.assert_array_equal(one.triangle[a], both.triangle[mine][b])
        np.testing.assert_allclose(one.depth[a], both.depth[mine][b], atol=1e-15)
        np.testing.assert_allclose(one.weights[a], both.weights[mine][b], atol=1e-15)


def test_admissibility_without_sorting_agrees_with_sorting() -> None:
    geometry = thesis_geometry(24)
    rng = np.random.default_rng(3)
    verdicts = set()
    for trial in range(40):
        vertices, triangles = machined_part() if trial % 2 else perturbed_sphere(1)
        noise = (0.002, 0.02, 0.05)[trial % 3]
        vertices = vertices + rng.normal(0, noise, vertices.shape)
        hits = views_hits(vertices, triangles, geometry.views)
        verdict = rays_admissible(hits)
        assert verdict == reference_admissible(hits), trial
        verdicts.add(verdict)
    assert verdicts == {True, False}  # both cases were exercised


def test_moments_ignore_the_noise_outside_the_shadow() -> None:
    # At 10 dB the noise of the empty detector, weighted by the squared distance, made
    # the covariance indefinite on this draw (seed 1) and the ellipsoid flat.
    geometry = thesis_geometry(64)
    truth = machined_part()
    clean = ellipsoid_of_projections(project(*truth, geometry), geometry)
    noisy = add_noise(project(*truth, geometry), 10.0, seed=1)
    whole = projection_moments(noisy, geometry, shadows=False)[2]
    assert np.linalg.eigvalsh(whole).min() < 0  # the failure
    for seed in (1, 2):
        noisy = add_noise(project(*truth, geometry), 10.0, seed=seed)
        mass, _, shadowed = projection_moments(noisy, geometry, shadows=True)
        assert np.all(np.linalg.eigvalsh(shadowed) > 0)
        covariance = projection_moments(noisy, geometry, shadows=None)[2]  # checked
        assert np.linalg.eigvalsh(covariance).min() > 0.01 * np.linalg.eigvalsh(covariance).max()
        # The default (over the shadows): within a few percent of the noise-free ellipsoid.
        radii = ellipsoid_of_projections(noisy, geometry).radii
        np.testing.assert_allclose(radii, clean.radii, rtol=0.03)
        eigenvalues = np.linalg.eigvalsh(shadowed)
        np.testing.assert_allclose(np.sqrt(5 * eigenvalues / mass), clean.radii, rtol=0.03)


# ------------------------------------------------------------------ planes as unknowns


def test_constrained_vertices_and_their_gradient() -> None:
    rng = np.random.default_rng(1)
    free = rng.normal(size=(30, 3))
    planes = np.c_[rng.normal(size=(4, 3)), rng.normal(size=4)] * 1.3  # not unit
    unit = planes / np.linalg.norm(planes[:, :3], axis=1)[:, None]
    pairs = np.array([(i, k) for i in range(30) for k in range(4) if rng.random() < 0.5])
    flats = vertex_flats(free, unit, pairs)
    assert all(len(index) for index, _ in flats)  # vertices on one, two and three planes
    vertices, cache = constrained_vertices(free, planes, flats)
    for index, which in flats:  # on their planes
        residual = np.einsum("gk,gsk->gs", vertices[index], unit[which, :3]) + unit[which, 3]
        assert np.abs(residual).max() < 1e-12
    weights = rng.normal(size=vertices.shape)

    def energy(x: np.ndarray, p: np.ndarray) -> float:
        v, _ = constrained_vertices(x, p, flats)
        return float(np.sum(weights * v) + 0.5 * np.sum(v**2))

    grad_free, grad_planes = constrained_gradient(weights + vertices, planes, cache)
    h = 1e-6
    for array, grad, which in ((free, grad_free, 0), (planes, grad_planes, 1)):
        for index in np.ndindex(array.shape):
            step = np.zeros_like(array)
            step[index] = h
            if which == 0:
                fd = (energy(free + step, planes) - energy(free - step, planes)) / (2 * h)
            else:
                fd = (energy(free, planes + step) - energy(free, planes - step)) / (2 * h)
            assert grad[index] == pytest.approx(fd, rel=1e-6, abs=1e-7)


def test_no_triangle_gets_three_vertices_on_one_line() -> None:
    # A strip of triangles along the edge of two planes: all its vertices are near both.
    vertices = np.array([[x, y, 0.0] for x in range(4) for y in (0.0, 0.01)])
    triangles = np.array([[0, 1, 2], [1, 3, 2], [2, 3, 4], [3, 5, 4], [4, 5, 6], [5, 7, 6]])
    planes = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    pairs = np.array([(i, k) for i in range(8) for k in range(2)])
    flats = vertex_flats(vertices, planes, pairs, triangles)
    on = {int(i): set(map(int, w)) for index, which in flats for i, w in zip(index, which)}
    for triangle in triangles:
        common = set.intersection(*(on.get(int(i), set()) for i in triangle))
        assert len(common) < 2


def test_cell_fit_recovers_the_planes_of_a_box() -> None:
    """Noise-free data of a tilted box: its six planes, started off by a degree and a
    pixel, are fitted back to the truth through the arrangement's cell."""
    geometry = thesis_geometry(32)
    pixel = geometry.views[0].pitch[0]
    rotation = np.linalg.qr(np.random.default_rng(4).normal(size=(3, 3)))[0]
    box, triangles = box_mesh((-0.2, -0.15, -0.1), (0.2, 0.15, 0.1))
    vertices = 0.5 + box @ rotation.T
    data = project(vertices, triangles, geometry)
    truth, _ = face_planes(vertices, triangles)
    rng = np.random.default_rng(5)
    start = truth.copy()
    start[:, :3] += rng.normal(0, 0.015, (6, 3))  # about a degree
    start[:, :3] /= np.linalg.norm(start[:, :3], axis=1)[:, None]
    start[:, 3] += rng.choice([-1, 1], 6) * pixel
    cells = arrangement_cells(vertices, triangles, start)
    assert len(cells[0]) == 1  # the box is one cell of its planes' arrangement
    fitted, before, after = fit_cells(start, cells[:3], geometry, data, iterations=60)
    assert after < 1e-3 * before
    for plane, true in zip(fitted, truth):
        assert np.degrees(np.arccos(min(1.0, plane[:3] @ true[:3]))) < 0.05
        assert abs(plane[3] - true[3]) < 0.02 * pixel


def test_match_faces_rule() -> None:
    geometry = thesis_geometry(32)
    pixel = geometry.views[0].pitch[0]
    truth = machined_part()
    planes, _ = face_planes(*truth)
    exact = match_faces(planes, *truth, truth, pixel)
    assert exact["matched"].all() and np.allclose(exact["area"], 1.0)
    tilted = planes.copy()  # one face's plane tilted by 2.5 degrees: no longer a match
    axis = np.cross(tilted[0, :3], [0.0, 0.0, 1.0])
    axis /= np.linalg.norm(axis)
    t = np.radians(2.5)
    tilted[0, :3] = np.cos(t) * tilted[0, :3] + np.sin(t) * np.cross(axis, tilted[0, :3])
    assert match_faces(tilted, *truth, truth, pixel)["matched"].sum() == 7
    shifted = planes.copy()
    shifted[3, 3] += 2 * pixel  # one moved by two pixels
    assert match_faces(shifted, *truth, truth, pixel)["matched"].sum() == 7


# ------------------------------------------------------------------ oblique rays (D.26)


def box_chords_along_rays(lower, upper, points, direction) -> np.ndarray:
    """Chord of the box along the rays ``points + s direction`` (slab method)."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lower - points) / direction
        t2 = (upper - points) / direction
    low = np.where(direction != 0, np.minimum(t1, t2), -np.inf)
    high = np.where(direction != 0, np.maximum(t1, t2), np.inf)
    inside = (direction != 0) | ((points > lower) & (points < upper))
    chord = np.maximum(high.min(axis=1) - low.max(axis=1), 0.0)
    return np.where(inside.all(axis=1), chord, 0.0)


def test_oblique_view_maps_points_as_d26() -> None:
    theta, phi, plane = 0.7, 0.6, 1.5
    view = View.on_plane(theta, phi, plane, origin=(-0.2, 0.1), pitch=0.03, size=40)
    points = np.random.default_rng(6).random((20, 3))
    x, y, z = points.T
    hat = np.c_[
        x - (z - plane) * np.cos(theta) * np.tan(phi),
        y - (z - plane) * np.sin(theta) * np.tan(phi),
    ]
    local = view.to_detector(points)[:, :2]
    np.testing.assert_allclose(local - (view.origin - view.plane_origin), hat, atol=1e-14)
    # and each pixel's ray crosses z = plane at its centre
    start = view.ray_points(view.origin[0], view.origin[1])[0]
    foot = start + (plane - start[2]) / view.direction[2] * view.direction
    np.testing.assert_allclose(foot[:2], view.plane_origin, atol=1e-14)
    assert view.ray_area == pytest.approx(0.03**2 * np.cos(phi))


def test_oblique_projection_of_a_box_matches_the_slab_method() -> None:
    lower, upper = (0.2, 0.3, 0.25), (0.7, 0.6, 0.8)
    vertices, triangles = box_mesh(lower, upper)
    geometry = thesis_geometry(32, plane=1.5)
    images = project(vertices, triangles, geometry)
    for image, view in zip(images, geometry.views):
        nu, nv = view.size
        i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
        plane_points = np.c_[
            view.plane_origin[0] + i.ravel() * view.pitch[0],
            view.plane_origin[1] + j.ravel() * view.pitch[1],
            np.full(i.size, 1.5),
        ]
        expected = box_chords_along_rays(lower, upper, plane_points, view.direction)
        np.testing.assert_allclose(image.ravel(), expected, atol=1e-12)


def test_oblique_view_equals_the_sheared_perpendicular_view() -> None:
    # theta = 0: u = (1, 0, -tan phi) = -u_perp / cos phi and v = -v_perp, so the plane
    # detector of pitch (du, dv) samples the rays of the perpendicular one of pitch
    # (du cos phi, dv), in reverse order (the digest's test 8).
    phi, du, dv, n = 0.8, 0.031, 0.027, 40
    shadow = np.array([0.5 + np.tan(phi), 0.5])  # of (0.5, 0.5, 0.5) on z = 1.5 (D.26)
    origin = shadow - (n - 1) / 2 * np.array([du, dv]) + 0.004  # off-centre a little
    oblique = View.on_plane(0.0, phi, 1.5, origin=origin, pitch=(du, dv), size=n)
    origin = -np.array(
        [np.cos(phi) * (oblique.origin[0] + (n - 1) * du), oblique.origin[1] + (n - 1) * dv]
    )
    straight = View.from_angles(0.0, phi, origin=origin, pitch=(du * np.cos(phi), dv), size=n)
    vertices, triangles = machined_part()
    a = project(vertices, triangles, Geometry((oblique,)))[0]
    b = project(vertices, triangles, Geometry((straight,)))[0]
    assert a.max() > 0.1
    np.testing.assert_allclose(a, b[::-1, ::-1], atol=1e-12)


def test_oblique_gradient_matches_finite_differences() -> None:
    geometry = thesis_geometry(24, plane=1.5)
    vertices, triangles = perturbed_sphere(1)
    data = project(vertices * 1.05 - 0.03, triangles, geometry)
    _, gradient, _ = data_term(vertices, triangles, geometry, data)
    h = 1e-7
    for i in np.random.default_rng(7).choice(len(vertices), 6, replace=False):
        for axis in range(3):
            step = np.zeros_like(vertices)
            step[i, axis] = h
            fd = (
                data_term(vertices + step, triangles, geometry, data)[0]
                - data_term(vertices - step, triangles, geometry, data)[0]
            ) / (2 * h)
            assert gradient[i, axis] == pytest.approx(fd, rel=1e-5, abs=1e-6)


def test_oblique_voxel_matrix_and_moments() -> None:
    geometry = thesis_geometry(24, plane=1.5)
    matrix = system_matrix(geometry, (0.25, 0.125, 0.25), 1 / 16, (8, 12, 6))
    vertices, triangles = box_mesh((0.25, 0.125, 0.25), (0.75, 0.875, 0.625))
    data = project(vertices, triangles, geometry)
    np.testing.assert_allclose(matrix @ np.ones(matrix.shape[1]), data.ravel(), atol=1e-12)
    # The moments weigh each pixel by its beam's cross-section (du dv cos phi): the
    # mass of every view is the volume (to the point sampling of this grid-aligned
    # box, a few percent; without the cos phi factor 30-40 % off).
    geometry = thesis_geometry(64, plane=1.5)
    data = project(vertices, triangles, geometry)
    for image, view in zip(data, geometry.views):
        assert image.sum() * view.ray_area == pytest.approx(0.140625, rel=0.08)
    mass, centroid, _ = projection_moments(data, geometry)
    assert mass == pytest.approx(volume(vertices, triangles), rel=0.03)
    np.testing.assert_allclose(centroid, vertices.mean(axis=0), atol=2e-3)


def test_views_json_with_a_detector_plane(tmp_path: Path) -> None:
    geometry = thesis_geometry(16, plane=1.5)
    vertices, triangles = machined_part()
    data = project(vertices, triangles, geometry)
    path = write_views(tmp_path / "VIEWS.json", data, geometry)
    assert all("plane" in view for view in json.loads(path.read_text())["views"])
    read = read_views(path)
    for got, want in zip(read.geometry.views, geometry.views):
        assert got.plane == 1.5
        np.testing.assert_allclose(got.u, want.u, atol=1e-12)
        np.testing.assert_allclose(got.origin, want.origin, atol=1e-12)
    np.testing.assert_allclose(project(vertices, triangles, read.geometry), data, atol=1e-12)
    # Angles and a centre, as the thesis gives them, also read.
    spec = {
        "angles": "radians",
        "pitch": 0.05,
        "plane": 1.5,
        "centre": [0.5, 0.5, 0.5],
        "views": [
            {"image": f"view{k + 1}.npy", "theta": theta, "phi": phi}
            for k, (theta, phi) in enumerate(THESIS_ANGLES)
        ],
    }
    (tmp_path / "ANGLES.json").write_text(json.dumps(spec))
    views = read_views(tmp_path / "ANGLES.json").geometry.views
    for view in views:  # the centre's shadow is at the image centre
        local = view.to_detector(np.array([[0.5, 0.5, 0.5]]))[0, :2]
        np.testing.assert_allclose((local - view.origin) / view.pitch, (7.5, 7.5), atol=1e-9)
    spec["views"][0]["phi"] = np.pi / 2
    (tmp_path / "FLAT.json").write_text(json.dumps(spec))
    with pytest.raises(InputError, match="cross the detector plane"):
        read_views(tmp_path / "FLAT.json")


def test_cli_reads_a_detector_plane(tmp_path: Path) -> None:
    # The thesis's acquisition end to end: oblique views onto z = 1.5 in VIEWS.json.
    geometry = thesis_geometry(32, plane=1.5)
    data = add_noise(project(*machined_part(), geometry), 20.0)
    views = write_views(tmp_path / "VIEWS.json", data, geometry)
    out, mesh, report = tmp_path / "part.step", tmp_path / "part.stl", tmp_path / "r.json"
    run = facetize(
        "radiographs", views, "-o", out, "--prior", "smooth", "--iterations", "10",
        "--mesh", mesh, "--report", report, "--quiet",
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert json.loads(report.read_text())["radiographs"]["views"] == 9
    import trimesh

    solid = trimesh.load(mesh)
    truth = machined_part()
    assert solid.volume == pytest.approx(volume(*truth), rel=0.1)
    centre = trimesh.Trimesh(*truth).center_mass
    pixel = np.sqrt(3) / 32  # the perpendicular detector pixel of this geometry
    np.testing.assert_allclose(solid.center_mass, centre, atol=0.5 * pixel)
