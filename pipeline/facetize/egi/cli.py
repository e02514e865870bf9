"""The work behind ``facetize egi``: read, reconstruct, build the solid, report."""

from __future__ import annotations

import time
from pathlib import Path

from .._version import __version__
from ..errors import FacetizeError, named
from ..simplify import Result
from .io import read_egi
from .solve import Method, reconstruct


def egi_result(path: str | Path, *, method: Method = "newton", merge: bool = False) -> Result:
    """Rebuild the polyhedron of an EGI file as a `Result` (facets, solid, report).

    Parameters
    ----------
    path : str or Path
        A ``.csv`` or ``.json`` EGI file (see `read_egi`).
    method : {"newton", "convex"}
        The solver of `reconstruct`.
    merge : bool
        Merge rows with the same normal (see `Egi`).

    Returns
    -------
    Result
        ``.facets`` (a `ConvexPolyhedron`), ``.shape`` (OCP solid), ``.report``.

    Raises
    ------
    InputError
        ``"<path>: <problem>"`` for a bad file or EGI.
    """
    from ..backends import ocp

    timings: dict[str, float] = {}
    start = time.perf_counter()
    egi = read_egi(path, merge_duplicates=merge)
    timings["read"] = round(time.perf_counter() - start, 4)
    try:
        start = time.perf_counter()
        polyhedron = reconstruct(egi, method=method)
        timings["reconstruct"] = round(time.perf_counter() - start, 4)
        start = time.perf_counter()
        shape = ocp.to_shape(polyhedron)
        info = ocp.shape_report(shape, checked=True)
        timings["brep"] = round(time.perf_counter() - start, 4)
    except FacetizeError as err:
        raise named(path, err) from err
    reconstruction = polyhedron.reconstruction
    assert reconstruction is not None
    report = {
        "input": str(path),
        "normals_in": sum(len(rows) for rows in egi.rows),
        "normals": len(egi),
        "faces": len(polyhedron),
        "total_area": egi.total_area(),
        "closure_error": egi.closure_error,
        "area_correction": egi.area_correction,
        **reconstruction.to_dict(),
        "volume_out": float(info["volume"]),
        "area_out": float(info["area"]),
        "valid": bool(info["valid"]),
        "closed": bool(info["closed"]),
        "timings": timings,
        "total_seconds": round(sum(timings.values()), 4),
        "version": __version__,
    }
    return Result(polyhedron, shape, report)


def egi_summary(report: dict) -> str:
    """Return a short, human-readable table of an EGI run's report."""
    rows = [
        ("input", str(report["input"])),
        ("normals", f"{report['normals']} (rows {report['normals_in']})"),
        ("faces out", str(report["faces"])),
        ("vanished", ", ".join(map(str, report["vanished"])) or "none"),
        ("closure error", f"{report['closure_error']:.3g}"),
        ("area residual", f"{report['area_residual']:.3g}"),
        ("method", f"{report['method']}, {report['iterations']} iterations"),
        ("volume", f"{report['volume_out']:.6g}"),
        ("valid, closed", f"{report['valid']}, {report['closed']}"),
        ("time", f"{report['total_seconds']:.2f} s"),
    ]
    width = max(len(name) for name, _ in rows)
    return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)
