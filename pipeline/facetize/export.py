"""Writing results: every file goes to a temporary name beside its target, then is renamed."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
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


def write_json(data: dict, path: str | Path) -> Path:
    """Write `data` as indented JSON to `path`, atomically."""
    target = check_output_path(path, (".json",))

    def writer(temporary: Path) -> None:
        temporary.write_text(json.dumps(data, indent=2) + "\n")

    return write_atomically(target, writer)
