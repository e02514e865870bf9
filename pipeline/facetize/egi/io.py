"""Reading EGI files: CSV (``nx, ny, nz, area`` with a header) and JSON."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from ..errors import FacetizeError, InputError, named
from .model import MAX_CLOSURE_ERROR, Egi

#: EGI file kinds, by suffix.
EGI_SUFFIXES = (".csv", ".json")
COLUMNS = ("nx", "ny", "nz", "area")


def read_egi(
    path: str | Path,
    *,
    merge_duplicates: bool = False,
    closure_tolerance: float = MAX_CLOSURE_ERROR,
) -> Egi:
    """Read an EGI file into a checked `Egi`.

    Parameters
    ----------
    path : str or Path
        ``.csv``: a header naming the columns ``nx, ny, nz, area`` (in any order; other
        columns are ignored), then one face per row. ``.json``: a list of
        ``{"normal": [nx, ny, nz], "area": a}``, or ``{"normals": [[...], ...],
        "areas": [...]}``.
    merge_duplicates, closure_tolerance
        See `Egi`.

    Returns
    -------
    Egi

    Raises
    ------
    InputError
        ``"<path>: <problem>"``: a missing, empty or unreadable file, an unknown
        extension, a missing column, a value that is not a number, or data that `Egi`
        refuses.
    """
    path = Path(path)
    try:
        if not path.exists():
            raise InputError("no such file")
        if path.is_dir():
            raise InputError("is a directory, not a file")
        suffix = path.suffix.lower()
        if suffix not in EGI_SUFFIXES:
            raise InputError(f"unknown extension {path.suffix!r}; an EGI is a .csv or .json file")
        try:
            text = path.read_text(encoding="utf-8-sig")
        except (OSError, UnicodeDecodeError) as err:
            raise InputError(f"cannot read the file: {err}") from None
        if not text.strip():
            raise InputError("the file is empty")
        normals, areas = _csv(text) if suffix == ".csv" else _json(text)
        return Egi(
            normals,
            areas,
            merge_duplicates=merge_duplicates,
            closure_tolerance=closure_tolerance,
        )
    except FacetizeError as err:
        raise named(path, err) from None


def _number(text: str, where: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise InputError(f"{where}: {text.strip()!r} is not a number") from None


def _csv(text: str) -> tuple[np.ndarray, np.ndarray]:
    rows = [row for row in csv.reader(io.StringIO(text)) if any(cell.strip() for cell in row)]
    header = [cell.strip().lower() for cell in rows[0]]
    missing = [name for name in COLUMNS if name not in header]
    if missing:
        raise InputError(
            f"the header {','.join(header)!r} lacks the column(s) {', '.join(missing)}; "
            "expected a header line nx,ny,nz,area"
        )
    columns = [header.index(name) for name in COLUMNS]
    values = []
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise InputError(f"row {line} has {len(row)} values, the header {len(header)}")
        values.append(
            [_number(row[c], f"row {line}, {COLUMNS[n]}") for n, c in enumerate(columns)]
        )
    if not values:
        raise InputError("the file has a header but no faces")
    table = np.array(values, dtype=np.float64)
    return table[:, :3], table[:, 3]


def _json(text: str) -> tuple[np.ndarray, np.ndarray]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise InputError(f"not valid JSON: {err}") from None
    form = 'a list of {"normal": [nx, ny, nz], "area": a} or {"normals": [...], "areas": [...]}'
    if isinstance(data, dict) and "normals" in data and "areas" in data:
        normals, areas = data["normals"], data["areas"]
    elif isinstance(data, list) and all(
        isinstance(item, dict) and "normal" in item and "area" in item for item in data
    ):
        normals = [item["normal"] for item in data]
        areas = [item["area"] for item in data]
    else:
        raise InputError(f"expected {form}")
    try:
        normals = np.array(normals, dtype=np.float64)
        areas = np.array(areas, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"the normals and areas must be numbers ({form})") from None
    if normals.ndim != 2 or normals.shape[1] != 3 or areas.shape != (len(normals),):
        raise InputError(
            f"expected one 3-vector normal and one area per face, got normals of shape "
            f"{normals.shape} and areas of shape {areas.shape}"
        )
    return normals, areas
