"""facetize.tomography: projector, gradient, priors, MAP reconstruction, voxel baseline, CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from facetize.tomography import Geometry, View, box_mesh, data_term, project, thesis_geometry
from facetize.tomography.gradient import projection_jacobian_column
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
from facetize.tomography.planar import planar_solid
from facetize.tomography.prior import smooth_prior, solid_angles
from facetize.tomography.synthetic import L_OUTLINE, add_noise, blob, machined_part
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
    matched = 0
    for face in faces:
        angle = np.degrees(np.arccos(np.clip(result.planes[:, :3] @ face[:3], -1, 1)))
        offset = np.abs(result.planes[:, 3] - face[3])
        matched += bool(np.any((angle < 10) & (offset < 0.04)))
    assert matched >= 6, result.planes
    assert len(result.planes) <= 10
    # The vertices lie on the part's surface, most within half a pixel.
    pixel = geometry.views[0].pitch[0]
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
