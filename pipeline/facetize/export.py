"""Writing results: every file goes to a temporary name beside its target, then is renamed."""

from __future__ import annotations

import json
import os
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any, Callable

from .errors import InputError, OutputError

#: Output formats of solids, by suffix.
SHAPE_SUFFIXES = (".step", ".stp", ".brep", ".stl", ".obj")


def check_output_path(path: str | Path, suffixes: tuple[str, ...] = SHAPE_SUFFIXES) -> Path:
    """Return `path` as a Path if it can be written: known suffix, existing directory.

    Raises
    ------
    InputError
        For an unknown suffix.
    OutputError
        When the directory does not exist or is not a directory.
    """
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise InputError(
            f"{path}: unknown output extension {path.suffix!r}; expected one of "
            + " ".join(suffixes)
        )
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{path}: the directory {str(parent)!r} does not exist")
    return path


@contextmanager
def staged(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` only if the body succeeds."""
    descriptor, temporary = tempfile.mkstemp(
        prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent if str(path.parent) else "."
    )
    os.close(descriptor)
    try:
        yield Path(temporary)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    os.replace(temporary, path)


def write_atomically(path: str | Path, writer: Callable[[Path], None]) -> Path:
    """Call ``writer(temporary)`` and rename the temporary file onto `path`."""
    path = Path(path)
    with staged(path) as temporary:
        writer(temporary)
        if not temporary.exists() or temporary.stat().st_size == 0:
            raise OutputError(f"{path}: nothing was written")
    return path


def export(shape_or_facets: Any, path: str | Path) -> Path:
    """Write a solid (OCP shape or `FacetModel`) to `path`, by its suffix, atomically.

    Parameters
    ----------
    shape_or_facets : OCP.TopoDS.TopoDS_Shape or FacetModel or Result
        What to write.
    path : str or Path
        ``.step``, ``.stp``, ``.brep``, ``.stl`` or ``.obj``.

    Returns
    -------
    Path
        The path written.
    """
    from .backends import ocp
    from .types import FacetModel

    target = check_output_path(path)
    shape = getattr(shape_or_facets, "shape", shape_or_facets)
    if isinstance(shape, FacetModel):
        shape = ocp.to_shape(shape)
    return write_atomically(target, lambda temporary: ocp.write_shape(shape, temporary))


def _add_timing(report: dict, stage: str, seconds: float) -> None:
    """Add a stage's seconds to a run's report that times its stages (and to its total)."""
    timings = report.get("timings")
    if timings is None:
        return
    timings[stage] = round(seconds, 4)
    report["total_seconds"] = round(sum(timings.values()), 4)


def write_result(
    result: Any,
    shape_path: Path,
    *,
    report_path: Path | None = None,
    picture_path: Path | None = None,
    extra_shapes: Sequence[tuple[Path, Any]] = (),
) -> None:
    """Write a run's files: all of them appear, or none (each staged, renamed at the end).

    Parameters
    ----------
    result : Result
        What `simplify` returned.
    shape_path : Path
        Where the solid goes (by its suffix).
    report_path : Path, optional
        Where the report goes, as indented JSON.
    picture_path : Path, optional
        Where the input/result picture goes (PNG); needs a mesh or B-rep input.
    extra_shapes : sequence of (Path, shape)
        More solids to write in the same all-or-nothing step (the demo's input).
    """
    from .backends import ocp
    from .picture import render_comparison

    if picture_path is not None and result.mesh is None:
        raise InputError(f"{picture_path}: pictures need a mesh or B-rep input")
    with ExitStack() as stack:
        for path, shape in extra_shapes:
            ocp.write_shape(shape, stack.enter_context(staged(path)))
        start = time.perf_counter()
        ocp.write_shape(result.shape, stack.enter_context(staged(shape_path)))
        _add_timing(result.report, "export", time.perf_counter() - start)
        if report_path is not None:
            report = json.dumps(result.report, indent=2) + "\n"
            stack.enter_context(staged(report_path)).write_text(report)
        if picture_path is not None:
            render_comparison(
                result.mesh, result.facets, stack.enter_context(staged(picture_path))
            )
