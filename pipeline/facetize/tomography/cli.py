"""``facetize radiographs VIEWS.json -o OUT.step``: few radiographs to a planar solid."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError

if TYPE_CHECKING:
    from ..simplify import Result
    from ..types import FacetModel, Mesh

PRIORS = ("smooth", "planar")


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``radiographs`` to the command line's subcommands."""
    parser = commands.add_parser(
        "radiographs",
        help="reconstruct a solid from a few parallel-beam radiographs",
        description="Reconstruct a closed polyhedron from parallel-beam radiographs "
        "(VIEWS.json: geometry and .npy/TIFF images) by the MAP of Soussen (2000), with "
        "the smooth solid-angle prior (written as the polyhedron itself, one face per "
        "triangle) or the piecewise-planar prior (written as its planar proxy: sharp faces "
        "on the planes it found).",
    )
    parser.add_argument("input", metavar="VIEWS.json")
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUT",
        help="the solid: .step .stp .brep .stl .obj",
    )
    parser.add_argument(
        "--prior", choices=PRIORS, default="planar", help="the shape prior (default planar)"
    )
    parser.add_argument(
        "--lambda",
        dest="lam",
        metavar="L",
        help="weight of the solid-angle prior (default 1e-3 ||d||^2)",
    )
    parser.add_argument(
        "--iterations", default="40", metavar="N", help="descent iterations (default 40)"
    )
    parser.add_argument(
        "--subdivisions",
        default="2",
        metavar="S",
        help="icosphere of the initial surface: 2 = 162 vertices (default), 3 = 642",
    )
    parser.add_argument(
        "--resolution",
        default="64",
        metavar="N",
        help="voxels along the largest extent for the planar proxy (default 64)",
    )
    parser.add_argument(
        "--mesh", metavar="MESH", help="also write the reconstructed mesh (.stl .obj .ply)"
    )
    parser.add_argument("--report", metavar="FILE.json", help="write the report as JSON")
    parser.add_argument("-q", "--quiet", action="store_true", help="no summary")


def _integer(text: str, name: str, low: int, high: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise InputError(f"{name} must be an integer, got {text!r}") from None
    if not low <= value <= high:
        raise InputError(f"{name} must be between {low} and {high}, got {value}")
    return value


def _weight(text: str | None) -> float | None:
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"--lambda must be a number, got {text!r}") from None
    if not np.isfinite(value) or value < 0:
        raise InputError(f"--lambda must be a finite number >= 0, got {text!r}")
    return value


def model_result(facets: FacetModel, mesh: Mesh) -> Result:
    """Return `facets` as a `Result`: its OpenCascade solid and the solid's own figures.

    Parameters
    ----------
    facets : FacetModel
        The model to write.
    mesh : Mesh
        The reconstructed polyhedron (`Result.mesh`).
    """
    from ..backends.ocp import shape_report
    from ..brep import to_shape
    from ..simplify import Result

    shape = to_shape(facets)  # the OCP backend, which checks what it builds
    info = shape_report(shape, checked=True)
    report = {key: info[key] for key in ("faces", "volume", "valid", "closed", "solids")}
    return Result(facets, shape, report, mesh)


def polyhedron_model(vertices: np.ndarray, triangles: np.ndarray) -> FacetModel:
    """Return the closed triangle mesh as a model whose faces are its triangles.

    Parameters
    ----------
    vertices : (n, 3) float64
        Vertex positions.
    triangles : (m, 3) int64
        Outward-oriented triangles.
    """
    from ..types import FacetModel

    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    normals = np.cross(b - a, c - a)
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    planes = np.c_[normals, -np.einsum("ij,ij->i", normals, a)]
    return FacetModel(
        vertices,
        [[np.asarray(t, dtype=np.int64)] for t in triangles],
        planes,
        np.full(len(triangles), -1, dtype=np.int64),
    )


def run(args: argparse.Namespace) -> int:
    """Run ``facetize radiographs``; return the exit status."""
    from ..export import check_output_path, write_atomically, write_result
    from ..types import Mesh
    from .io import read_views
    from .map import reconstruct

    output = check_output_path(args.output)
    report_path = check_output_path(args.report, (".json",)) if args.report else None
    mesh_path = check_output_path(args.mesh, (".stl", ".obj", ".ply")) if args.mesh else None
    try:
        lam = _weight(args.lam)
        iterations = _integer(args.iterations, "--iterations", 1, 10000)
        subdivisions = _integer(args.subdivisions, "--subdivisions", 1, 4)
        resolution = _integer(args.resolution, "--resolution", 8, 1024)
    except InputError as err:
        raise InputError(f"{args.input}: {err}") from None
    radiographs = read_views(args.input)
    try:
        rec = reconstruct(
            radiographs.data,
            radiographs.geometry,
            prior=args.prior,
            lam=lam,
            iterations=iterations,
            subdivisions=subdivisions,
        )
    except InputError as err:
        raise InputError(f"{args.input}: {err}") from None
    mesh = Mesh(rec.vertices, rec.triangles)
    result = None
    if args.prior == "planar" and len(rec.planes):
        from ..errors import FacetizeError
        from .planar import planar_solid
        from .proxy import planar_model

        grid = planar_solid(rec.vertices, rec.triangles, rec.planes, resolution=resolution)
        try:
            result = model_result(planar_model(grid, rec.planes), mesh)
        except FacetizeError as err:
            print(
                f"facetize: warning: {args.input}: the planar proxy failed ({err}); "
                "writing the reconstructed polyhedron instead",
                file=sys.stderr,
            )
    if result is None:
        result = model_result(polyhedron_model(rec.vertices, rec.triangles), mesh)
    result.report["radiographs"] = {
        "views": len(radiographs.geometry),
        "detector": list(radiographs.geometry.shape[1:]),
        "prior": rec.prior,
        "vertices": len(rec.vertices),
        "triangles": len(rec.triangles),
        "planes": len(rec.planes),
        "energy_initial": rec.history[0],
        "energy_final": rec.history[-1],
        "iterations": len(rec.history) - 1,
        "seconds": rec.seconds,
    }
    write_result(result, output, report_path=report_path)
    if mesh_path is not None:
        import trimesh

        shape = trimesh.Trimesh(rec.vertices, rec.triangles, process=False)
        write_atomically(
            mesh_path, lambda temporary: shape.export(temporary, file_type=mesh_path.suffix[1:])
        )
    if not args.quiet:
        info = result.report["radiographs"]
        print(
            f"{info['views']} views of {info['detector'][0]} x {info['detector'][1]}, "
            f"{args.prior} prior: {info['vertices']} vertices, {info['planes']} planes, "
            f"J {info['energy_initial']:.4g} -> {info['energy_final']:.4g} in "
            f"{info['seconds']:.2f} s; {result.report['faces']} faces -> {output}",
            file=sys.stdout,
        )
    return 0
