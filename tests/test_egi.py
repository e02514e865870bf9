"""facetize.egi: EGI checks, reconstruction (closed forms, random polytopes), CLI."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from parts import l_prism
from scipy.spatial import ConvexHull

import facetize
from facetize.backends import ocp
from facetize.egi import (
    ClosureWarning,
    Egi,
    egi_of,
    read_egi,
    reconstruct,
    support_polytope,
)
from facetize.errors import InputError
from facetize.types import area_vector

METHODS = ("newton", "convex")


def box_egi(a: float, b: float, c: float) -> Egi:
    normals = np.vstack([np.eye(3), -np.eye(3)])
    areas = np.array([b * c, a * c, a * b] * 2)
    return Egi(normals, areas)


def face_areas(model: facetize.FacetModel) -> np.ndarray:
    return np.array([np.linalg.norm(area_vector(model.vertices[f[0]])) for f in model.faces])


def hull_polytope(faces: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points on a sphere -> hull with `faces` triangles: (vertices, area vectors, h)."""
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(faces // 2 + 2, 3))
    points /= np.linalg.norm(points, axis=1)[:, None]
    hull = ConvexHull(points)
    assert len(hull.simplices) == faces
    a, b, c = (points[hull.simplices[:, n]] for n in range(3))
    vectors = np.cross(b - a, c - a) / 2
    vectors *= np.sign(np.einsum("ij,ij->i", vectors, hull.equations[:, :3]))[:, None]
    return points, vectors, -hull.equations[:, 3]


def check_solid(model: facetize.FacetModel) -> dict:
    info = ocp.shape_report(ocp.to_shape(model))
    assert info["valid"] and info["closed"] and info["solids"] == 1
    assert info["faces"] == len(model)
    return info


# --------------------------------------------------------------------------- closed forms


@pytest.mark.parametrize("method", METHODS)
def test_cube(method: str) -> None:
    model = reconstruct(box_egi(2, 2, 2), method=method)
    assert len(model) == 6 and len(model.vertices) == 8
    assert model.volume() == pytest.approx(8, rel=1e-12)
    np.testing.assert_allclose(face_areas(model), 4, rtol=1e-12)
    extent = model.vertices.max(axis=0) - model.vertices.min(axis=0)
    np.testing.assert_allclose(extent, 2, rtol=1e-12)
    np.testing.assert_allclose(model.vertices.mean(axis=0), 0, atol=1e-12)  # centred
    assert check_solid(model)["volume"] == pytest.approx(8, rel=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_box_with_unequal_sides(method: str) -> None:
    model = reconstruct(box_egi(1, 2, 5), method=method)
    extent = model.vertices.max(axis=0) - model.vertices.min(axis=0)
    np.testing.assert_allclose(extent, [1, 2, 5], rtol=1e-10)
    assert model.volume() == pytest.approx(10, rel=1e-10)
    check_solid(model)


@pytest.mark.parametrize("method", METHODS)
def test_regular_tetrahedron(method: str) -> None:
    corners = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    normals = -corners / np.sqrt(3)  # face opposite each corner
    model = reconstruct(Egi(normals, np.full(4, 2 * np.sqrt(3))), method=method)
    assert len(model) == 4 and len(model.vertices) == 4
    assert model.volume() == pytest.approx(8 / 3, rel=1e-10)
    centred = model.vertices - model.vertices.mean(axis=0)
    gaps = np.linalg.norm(centred[:, None] - corners[None], axis=2).min(axis=1)
    assert gaps.max() < 1e-9  # the same corners, up to translation
    check_solid(model)


@pytest.mark.parametrize("method", METHODS)
def test_regular_octahedron_has_six_vertices(method: str) -> None:
    signs = np.array([[x, y, z] for x in (1, -1) for y in (1, -1) for z in (1, -1)], float)
    model = reconstruct(Egi(signs, np.full(8, np.sqrt(3) / 2)), method=method)
    # Degree-4 vertices: Qhull gives two triangles each, merged into one vertex.
    assert len(model) == 8 and len(model.vertices) == 6
    assert model.volume() == pytest.approx(4 / 3, rel=1e-10)
    assert all(len(face[0]) == 3 for face in model.faces)
    check_solid(model)


@pytest.mark.parametrize("method", METHODS)
def test_regular_prism(method: str) -> None:
    sides, edge, height = 7, 1.5, 3.0
    angles = 2 * np.pi * np.arange(sides) / sides
    normals = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(sides)])
    polygon = sides * edge**2 / (4 * np.tan(np.pi / sides))
    normals = np.vstack([normals, [0, 0, 1], [0, 0, -1]])
    areas = np.concatenate([np.full(sides, edge * height), [polygon, polygon]])
    model = reconstruct(Egi(normals, areas), method=method)
    assert model.volume() == pytest.approx(polygon * height, rel=1e-10)
    np.testing.assert_allclose(np.sort(face_areas(model)), np.sort(areas), rtol=1e-10)
    z = model.vertices[:, 2]
    assert z.max() - z.min() == pytest.approx(height, rel=1e-10)
    check_solid(model)


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("faces", [20, 100, 500])
def test_random_polytopes_round_trip(faces: int) -> None:
    points, vectors, _ = hull_polytope(faces, seed=faces)
    egi = Egi.from_area_vectors(vectors)
    diameter = np.linalg.norm(points[:, None] - points[None], axis=2).max()
    results = {}
    for method in METHODS:
        model = reconstruct(egi, method=method)
        report = model.reconstruction
        assert report.converged and report.vanished == [] and len(model) == faces
        # Face areas, per normal, within 1e-9 relative.
        areas = face_areas(model)
        np.testing.assert_allclose(areas, egi.areas[model.segments], rtol=1e-9)
        # Up to translation: the centroids coincide, then compare the vertex sets
        # (the Hausdorff distance of the hulls is at most that of their vertices).
        original = points - _centroid(points)
        rebuilt = model.vertices - _centroid(model.vertices)
        gaps = np.linalg.norm(original[:, None] - rebuilt[None], axis=2)
        hausdorff = max(gaps.min(axis=0).max(), gaps.min(axis=1).max())
        assert hausdorff <= 1e-6 * diameter
        assert len(model.vertices) == len(points)  # degree-6 vertices merged back
        results[method] = model
    info = check_solid(results["newton"])
    assert info["volume"] == pytest.approx(ConvexHull(points).volume, rel=1e-9)
    # Both methods agree on the support vector (both centred on the centroid).
    np.testing.assert_allclose(
        results["newton"].reconstruction.support,
        results["convex"].reconstruction.support,
        atol=1e-9 * diameter,
    )


def _centroid(vertices: np.ndarray) -> np.ndarray:
    hull = ConvexHull(vertices)
    tetra = vertices[hull.simplices]
    centre = vertices.mean(axis=0)
    volumes = np.abs(
        np.einsum(
            "ij,ij->i", tetra[:, 0] - centre, np.cross(tetra[:, 1] - centre, tetra[:, 2] - centre)
        )
    )
    middles = (tetra.sum(axis=1) + centre) / 4
    return (volumes[:, None] * middles).sum(axis=0) / volumes.sum()


def test_invariances() -> None:
    _, vectors, _ = hull_polytope(40, seed=3)
    egi = Egi.from_area_vectors(vectors)
    base = reconstruct(egi)
    # Scaling the areas by t^2 scales the polytope by t.
    scaled = reconstruct(Egi(egi.normals, 4 * egi.areas))
    assert scaled.volume() == pytest.approx(8 * base.volume(), rel=1e-9)
    # A permutation of the input permutes the faces.
    order = np.random.default_rng(0).permutation(len(egi))
    permuted = reconstruct(Egi(egi.normals[order], egi.areas[order]))
    np.testing.assert_allclose(
        permuted.reconstruction.support, base.reconstruction.support[order], atol=1e-9
    )
    # A rotation rotates it.
    c, s = np.cos(0.7), np.sin(0.7)
    rotation = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    rotated = reconstruct(Egi(egi.normals @ rotation.T, egi.areas))
    np.testing.assert_allclose(
        rotated.reconstruction.support, base.reconstruction.support, atol=1e-9
    )


def test_polytope_derivatives() -> None:
    rng = np.random.default_rng(5)
    normals = rng.normal(size=(30, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    h = rng.uniform(1, 2, 30)
    polytope = support_polytope(normals, h)
    hessian = polytope.hessian().toarray()
    step = 1e-6
    numeric_s, numeric_h = [], []
    for j in range(30):
        e = np.zeros(30)
        e[j] = step
        up, down = support_polytope(normals, h + e), support_polytope(normals, h - e)
        numeric_s.append((up.volume - down.volume) / (2 * step))
        numeric_h.append((up.areas - down.areas) / (2 * step))
    np.testing.assert_allclose(numeric_s, polytope.areas, atol=1e-7)  # grad V = S
    np.testing.assert_allclose(np.array(numeric_h).T, hessian, atol=1e-6)
    np.testing.assert_allclose(hessian @ normals, 0, atol=1e-12)  # translations
    np.testing.assert_allclose(hessian @ h, 2 * polytope.areas, atol=1e-12)  # Euler
    assert polytope.volume == pytest.approx(ConvexHull(polytope.points).volume, rel=1e-12)


# --------------------------------------------------------------------------- perturbed


def test_noisy_areas_warn_and_give_the_closest_closed_egi() -> None:
    _, vectors, _ = hull_polytope(100, seed=7)
    normals = vectors / np.linalg.norm(vectors, axis=1)[:, None]
    areas = np.linalg.norm(vectors, axis=1)
    noisy = areas * (1 + 0.01 * np.random.default_rng(1).standard_normal(len(areas)))
    with pytest.warns(ClosureWarning, match="do not close"):
        egi = Egi(normals, noisy)
    assert 0 < egi.closure_error < 0.05
    np.testing.assert_allclose(egi.areas @ egi.normals, 0, atol=1e-12)
    # The least-squares-closest: the projection onto {N^T a = 0}.
    projected = noisy - normals @ np.linalg.lstsq(normals, noisy, rcond=None)[0]
    np.testing.assert_allclose(egi.areas, projected, rtol=1e-12)
    model = reconstruct(egi)
    assert model.reconstruction.converged
    np.testing.assert_allclose(face_areas(model), egi.areas[model.segments], rtol=1e-9)


def test_exact_egi_does_not_warn() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        box_egi(1, 2, 3)


def test_closure_far_off_is_an_error() -> None:
    normals = np.vstack([np.eye(3), -np.eye(3)])
    with pytest.raises(InputError, match="do not close"):
        Egi(normals, [1, 1, 1, 3, 1, 1])


@pytest.mark.parametrize(
    ("normals", "areas", "fragment"),
    [
        (np.vstack([np.eye(3), -np.eye(3)]), [1, 1, 0, 1, 1, 1], "area 2 is 0"),
        (np.vstack([np.eye(3), -np.eye(3)]), [1, 1, -1, 1, 1, 1], "positive area"),
        (np.vstack([np.eye(3), -np.eye(3)]), [1, np.nan, 1, 1, 1, 1], "finite"),
        (np.vstack([np.eye(3), [[np.nan, 0, 0]] * 3]), [1] * 6, "NaN"),
        (np.vstack([np.eye(3), [[0, 0, 0], [0, -1, 0], [0, 0, -1]]]), [1] * 6, "zero"),
        ([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], [1] * 4, "half-space"),
        ([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]], [1] * 4, "half-space"),
        ([[1, 0, 0], [0, 1, 0], [-1, -1, 0], [0, 0, 1], [0, 0, -1]][:3], [1] * 3, "at least 4"),
        (
            [[1, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
            [1, 1, 2, 1, 1, 1, 1],
            "same direction",
        ),
        (np.ones((6, 2)), [1] * 6, "(k, 3)"),
        (np.vstack([np.eye(3), -np.eye(3)]), [1] * 5, "one per normal"),
    ],
)
def test_bad_egis(normals: object, areas: object, fragment: str) -> None:
    with pytest.raises(InputError, match=None) as error:
        Egi(normals, areas)
    assert fragment in str(error.value)


def test_merge_duplicates() -> None:
    normals = [[1, 0, 0], [2, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
    egi = Egi(normals, [2, 4, 6, 3, 3, 2, 2], merge_duplicates=True)
    assert len(egi) == 6 and egi.rows[0] == [0, 1]
    np.testing.assert_allclose(egi.areas, [6, 6, 3, 3, 2, 2])
    model = reconstruct(egi)
    extent = model.vertices.max(axis=0) - model.vertices.min(axis=0)
    np.testing.assert_allclose(extent, [1, 2, 3], rtol=1e-10)


def test_unknown_method() -> None:
    with pytest.raises(InputError, match="unknown method"):
        reconstruct(box_egi(1, 1, 1), method="magic")  # type: ignore[arg-type]


# --------------------------------------------------------------------------- egi_of


def test_egi_of_a_non_convex_model_merges_parallel_faces() -> None:
    model = ocp.facets_of(l_prism())  # 8 faces, two pairs parallel
    egi = egi_of(model)
    assert len(egi) == 6
    by_normal = {tuple(np.round(n).astype(int)): a for n, a in zip(egi.normals, egi.areas)}
    expected = {(1, 0, 0): 600, (-1, 0, 0): 600, (0, 1, 0): 800, (0, 0, 1): 640}
    for normal, area in expected.items():
        assert by_normal[normal] == pytest.approx(area)
    assert egi.closure_error < 1e-12


def test_egi_of_refuses_open_models() -> None:
    model = ocp.facets_of(l_prism())
    open_model = facetize.FacetModel(
        model.vertices, model.faces[1:], model.planes[1:], model.segments[1:]
    )
    with pytest.raises(InputError, match="watertight"):
        egi_of(open_model)


def test_simplify_convex_on_an_l_prism() -> None:
    result = facetize.simplify(l_prism(), resolution=64, progress=False, convex=True)
    info = ocp.shape_report(result.shape)
    assert info["valid"] and info["closed"] and info["faces"] == 6
    normals = result.facets.planes[:, :3]
    assert np.allclose(np.abs(normals).max(axis=1), 1)  # the L's six axis directions
    # The proxy's EGI is the (merged) EGI of the planar model it replaces ...
    planar = facetize.simplify(l_prism(), resolution=64, progress=False)
    expected = egi_of(planar.facets)
    np.testing.assert_allclose(
        face_areas(result.facets), expected.areas[result.facets.segments], rtol=1e-9
    )
    # ... which is the L's EGI up to the voxel error: a box of sides a, b, c.
    a, b, c = (np.sqrt(600 * 800 * 640) / area for area in (600, 800, 640))
    extent = np.array(info["bbox"][1]) - np.array(info["bbox"][0])
    np.testing.assert_allclose(extent, [a, b, c], rtol=0.03)
    assert result.report["convex"]["converged"] and result.report["distance_bound"] is None
    assert result.report["faces"] == 6


# --------------------------------------------------------------------------- CLI


def run_cli(*args: object) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "facetize.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=600,
    )


def assert_bad(run: subprocess.CompletedProcess, name: str, fragment: str, out_dir: Path) -> None:
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr
    assert lines[0].startswith("facetize: error: "), lines[0]
    assert name in lines[0] and fragment in lines[0], lines[0]
    assert list(out_dir.iterdir()) == [], "a failed run left files behind"


BOX_ROWS = [(1, 0, 0, 6), (-1, 0, 0, 6), (0, 1, 0, 3), (0, -1, 0, 3), (0, 0, 1, 2), (0, 0, -1, 2)]


@pytest.mark.parametrize("form", ["csv", "json list", "json arrays"])
def test_cli_egi_writes_solid_and_report(form: str, tmp_path: Path) -> None:
    if form == "csv":
        path = tmp_path / "box.csv"
        path.write_text(
            "area,nx,ny,nz\n" + "".join(f"{r[3]},{r[0]},{r[1]},{r[2]}\n" for r in BOX_ROWS)
        )
    elif form == "json list":
        path = tmp_path / "box.json"
        path.write_text(json.dumps([{"normal": r[:3], "area": r[3]} for r in BOX_ROWS]))
    else:
        path = tmp_path / "box.json"
        path.write_text(
            json.dumps({"normals": [r[:3] for r in BOX_ROWS], "areas": [r[3] for r in BOX_ROWS]})
        )
    out = tmp_path / "out"
    out.mkdir()
    run = run_cli("egi", path, "-o", out / "box.step", "--report", out / "box.json")
    assert run.returncode == 0, run.stderr
    assert "faces out" in run.stdout and run.stderr == ""
    report = json.loads((out / "box.json").read_text())
    assert report["faces"] == 6 and report["valid"] and report["closed"]
    assert report["volume_out"] == pytest.approx(6, rel=1e-10)  # a 1 x 2 x 3 box
    back = ocp.shape_report(ocp.read_shape(out / "box.step"))
    assert back["valid"] and back["faces"] == 6
    assert back["volume"] == pytest.approx(6, rel=1e-6)


def test_cli_egi_convex_method_and_warning(tmp_path: Path) -> None:
    path = tmp_path / "box.csv"
    rows = list(BOX_ROWS)
    rows[1] = (-1, 0, 0, 6.2)
    path.write_text("nx,ny,nz,area\n" + "".join(",".join(map(str, r)) + "\n" for r in rows))
    run = run_cli("egi", path, "-o", tmp_path / "box.brep", "--method", "convex", "-q")
    assert run.returncode == 0, run.stderr
    assert run.stdout == ""
    assert run.stderr.startswith(f"facetize: warning: {path}: the areas do not close")
    assert (tmp_path / "box.brep").stat().st_size > 0


def bad_egi_files(tmp: Path) -> dict[str, tuple[Path, str]]:
    def write(name: str, text: str) -> Path:
        (tmp / name).write_text(text)
        return tmp / name

    box = "".join(",".join(map(str, r)) + "\n" for r in BOX_ROWS)
    return {
        "missing": (tmp / "missing.csv", "no such file"),
        "empty": (write("empty.csv", ""), "empty"),
        "extension": (write("box.txt", box), "unknown extension"),
        "no header": (write("noheader.csv", box), "header"),
        "not a number": (
            write("word.csv", "nx,ny,nz,area\n" + box + "1,0,zero,1\n"),
            "not a number",
        ),
        "short row": (write("short.csv", "nx,ny,nz,area\n" + box + "1,0,1\n"), "row 8"),
        "zero area": (
            write("zero.csv", "nx,ny,nz,area\n" + box.replace(",6\n", ",0\n", 1)),
            "area 0 is 0",
        ),
        "nan": (write("nan.csv", "nx,ny,nz,area\n" + box.replace("1,0,0", "nan,0,0", 1)), "NaN"),
        "half-space": (
            write("half.csv", "nx,ny,nz,area\n1,0,0,1\n0,1,0,1\n0,0,1,1\n1,1,1,1\n"),
            "half-space",
        ),
        "three": (
            write("three.csv", "nx,ny,nz,area\n1,0,0,1\n0,1,0,1\n-1,-1,0,1.4\n"),
            "at least 4",
        ),
        "duplicates": (write("dup.csv", "nx,ny,nz,area\n" + box + "1,0,0,1\n"), "same direction"),
        "far from closed": (
            write("open.csv", "nx,ny,nz,area\n" + box.replace(",6\n", ",16\n", 1)),
            "do not close",
        ),
        "bad json": (write("bad.json", "{nope"), "not valid JSON"),
        "json shape": (write("shape.json", json.dumps({"normal": [1, 0, 0]})), "expected"),
        "json ragged": (
            write("ragged.json", json.dumps({"normals": [[1, 0]], "areas": [1]})),
            "3-vector",
        ),
    }


@pytest.mark.parametrize(
    "case",
    [
        "missing",
        "empty",
        "extension",
        "no header",
        "not a number",
        "short row",
        "zero area",
        "nan",
        "half-space",
        "three",
        "duplicates",
        "far from closed",
        "bad json",
        "json shape",
        "json ragged",
    ],
)
def test_cli_egi_bad_files(case: str, tmp_path: Path) -> None:
    inputs = tmp_path / "in"
    inputs.mkdir()
    path, fragment = bad_egi_files(inputs)[case]
    out = tmp_path / "out"
    out.mkdir()
    run = run_cli("egi", path, "-o", out / "x.step", "--report", out / "x.json")
    assert_bad(run, path.name, fragment, out)


def test_cli_egi_merge_duplicates(tmp_path: Path) -> None:
    path = tmp_path / "dup.csv"
    rows = [*BOX_ROWS[:1], (1, 0, 0, 0.0001), *BOX_ROWS[1:]]
    rows[0] = (1, 0, 0, 5.9999)
    path.write_text("nx,ny,nz,area\n" + "".join(",".join(map(str, r)) + "\n" for r in rows))
    run = run_cli("egi", path, "-o", tmp_path / "x.step", "--merge-duplicates", "-q")
    assert run.returncode == 0, run.stderr
    assert read_egi(path, merge_duplicates=True).areas[0] == pytest.approx(6)


def test_cli_egi_bad_output(tmp_path: Path) -> None:
    path = tmp_path / "in" / "box.csv"
    path.parent.mkdir()
    path.write_text("nx,ny,nz,area\n" + "".join(",".join(map(str, r)) + "\n" for r in BOX_ROWS))
    out = tmp_path / "out"
    out.mkdir()
    assert_bad(run_cli("egi", path, "-o", out / "x.dwg"), "x.dwg", "unknown output extension", out)


def test_cli_simplify_convex(tmp_path: Path) -> None:
    import cadquery as cq

    step = tmp_path / "l.step"
    cq.exporters.export(l_prism(), str(step))
    out = tmp_path / "out"
    out.mkdir()
    run = run_cli(
        "simplify",
        step,
        "-o",
        out / "c.step",
        "--convex",
        "--resolution",
        "48",
        "--report",
        out / "c.json",
    )
    assert run.returncode == 0, run.stderr
    report = json.loads((out / "c.json").read_text())
    assert report["faces"] == 6 and report["valid"] and report["convex"]["converged"]
    assert "convex proxy" in run.stdout
