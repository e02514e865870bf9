"""What a batch works on: parts found from files, folders, globs or a manifest, with options.

A `Part` is one input file, the output it goes to and the `simplify` options it gets. The
options are kept in one canonical, JSON-serialisable form (`normalise_options`), so that
a part's options can be compared with those of a previous run (``--resume``).
"""

from __future__ import annotations

import csv
import glob
import hashlib
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..io import INPUT_SUFFIXES, OUTPUT_SUFFIXES

#: The `simplify` keyword arguments a batch passes on, with their defaults.
DEFAULT_OPTIONS: dict[str, Any] = {
    "pitch": None,
    "resolution": None,
    "thickness": "1/1",
    "max_memory": 2 * 2**30,
    "fill": "auto",
    "convex": False,
    "largest": False,
    "min_volume": None,
    "threshold": None,
    "raw_shape": None,
    "raw_dtype": None,
}

#: Manifest column names (and their command-line spellings) for each option.
_ALIASES = {
    "pitch": "pitch",
    "resolution": "resolution",
    "thickness": "thickness",
    "max_memory": "max_memory",
    "max-memory": "max_memory",
    "fill": "fill",
    "convex": "convex",
    "largest": "largest",
    "min_volume": "min_volume",
    "min-volume": "min_volume",
    "threshold": "threshold",
    "raw_shape": "raw_shape",
    "shape": "raw_shape",
    "raw_dtype": "raw_dtype",
    "dtype": "raw_dtype",
}

_TRUE = {"1", "true", "yes", "y", "on"}
_FALSE = {"0", "false", "no", "n", "off"}


@dataclass(frozen=True)
class Part:
    """One part of a batch.

    Attributes
    ----------
    input : Path
        The input file, absolute.
    output : Path
        The output file, absolute (under the batch's output folder unless a manifest
        says otherwise).
    options : dict
        The canonical `simplify` options (`normalise_options`).
    """

    input: Path
    output: Path
    options: dict[str, Any] = field(hash=False)

    @property
    def options_json(self) -> str:
        """The options as canonical JSON (sorted keys, no spaces): part of the resume key."""
        return canonical_json(self.options)


def canonical_json(value: Any) -> str:
    """Return `value` as JSON with sorted keys and no spaces."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def file_sha256(path: str | Path, chunk: int = 1 << 20) -> str:
    """Return the hex SHA-256 of the bytes of `path`."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        while block := stream.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def _boolean(name: str, value: object) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    raise InputError(f"{name} must be true or false, got {value!r}")


def _one_option(name: str, value: object) -> Any:
    """Return option `name` checked and in canonical form (`value` not None)."""
    from ..cli import parse_size
    from ..ct import check_min_volume
    from ..io import check_threshold, parse_raw_shape
    from ..segment import parse_thickness
    from ..voxel import FILL_MODES

    if name == "pitch":
        try:
            pitch = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise InputError(f"pitch must be a positive finite number, got {value!r}") from None
        if not (pitch > 0 and pitch != float("inf")):
            raise InputError(f"pitch must be a positive finite number, got {value!r}")
        return pitch
    if name == "resolution":
        try:
            resolution = int(str(value).strip()) if not isinstance(value, int) else value
        except ValueError:
            raise InputError(f"resolution must be an integer >= 4, got {value!r}") from None
        if isinstance(resolution, bool) or resolution < 4:
            raise InputError(f"resolution must be an integer >= 4, got {value!r}")
        return resolution
    if name == "thickness":
        p, q = parse_thickness(value.strip() if isinstance(value, str) else value)  # type: ignore[arg-type]
        return f"{p}/{q}"
    if name == "max_memory":
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if value <= 0:
                raise InputError(f"max_memory must be a positive size, got {value!r}")
            return int(value)
        return parse_size(str(value))
    if name == "fill":
        if value not in FILL_MODES:
            raise InputError(f"fill must be one of {', '.join(FILL_MODES)}, got {value!r}")
        return value
    if name in ("convex", "largest"):
        return _boolean(name, value)
    if name == "min_volume":
        return check_min_volume(value)
    if name == "threshold":
        return check_threshold(value)
    if name == "raw_shape":
        return list(parse_raw_shape(value))  # type: ignore[arg-type]
    if name == "raw_dtype":
        import numpy as np

        try:
            np.dtype(str(value))
        except TypeError:
            raise InputError(f"dtype: {value!r} is not a numpy type") from None
        return str(value)
    raise InputError(f"unknown option {name!r}")


def normalise_options(
    options: Mapping[str, Any], base: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """Return `base` (default: `DEFAULT_OPTIONS`) updated by `options`, checked, canonical.

    Parameters
    ----------
    options : mapping
        Option names (`simplify`'s keywords, or the command line's spellings such as
        ``min-volume``, ``shape``, ``dtype``) to values; strings are parsed as on the
        command line; None and empty strings leave the base value.
    base : mapping, optional
        Options already canonical; `pitch` and `resolution` replace each other.

    Returns
    -------
    dict
        Every key of `DEFAULT_OPTIONS`, JSON-serialisable.

    Raises
    ------
    InputError
        An unknown option, a bad value, or both `pitch` and `resolution`.
    """
    merged = dict(DEFAULT_OPTIONS if base is None else base)
    given: dict[str, Any] = {}
    for key, value in options.items():
        name = _ALIASES.get(key)
        if name is None:
            raise InputError(
                f"unknown option {key!r}; expected one of " + ", ".join(sorted(DEFAULT_OPTIONS))
            )
        if value is None or (isinstance(value, str) and not value.strip()):
            continue
        given[name] = _one_option(name, value)
    if "pitch" in given and "resolution" in given:
        raise InputError("give either pitch or resolution, not both")
    if "pitch" in given:
        merged["resolution"] = None
    if "resolution" in given:
        merged["pitch"] = None
    merged.update(given)
    return merged


#: Options for voxel volume files only, and for meshes and B-reps only.
VOLUME_ONLY = ("threshold", "raw_shape", "raw_dtype", "largest", "min_volume")
SURFACE_ONLY = ("resolution", "fill")


def applicable_options(path: str | Path, options: Mapping[str, Any]) -> dict[str, Any]:
    """Return `options` without those that do not apply to the kind of file `path` is.

    A batch's options are for the parts they apply to: a voxel volume gets no
    `resolution` or `fill` (it keeps its own voxels), a mesh or B-rep no `threshold`,
    `raw_shape`, `raw_dtype`, `largest` or `min_volume`; these take their defaults.
    """
    from ..io import VOLUME_SUFFIXES

    volume = Path(path).suffix.lower() in VOLUME_SUFFIXES
    dropped = SURFACE_ONLY if volume else VOLUME_ONLY
    return {k: (DEFAULT_OPTIONS[k] if k in dropped else v) for k, v in options.items()}


def _has_magic(text: str) -> bool:
    return glob.has_magic(text)


def _glob_base(pattern: str) -> Path:
    """Return the folder of a glob pattern before its first wildcard."""
    parts = Path(pattern).parts
    base: list[str] = []
    for part in parts:
        if _has_magic(part):
            break
        base.append(part)
    return Path(*base) if base else Path(".")


def _is_under(path: Path, folder: Path | None) -> bool:
    if folder is None:
        return False
    try:
        path.relative_to(folder)
    except ValueError:
        return False
    return True


def _known(path: Path) -> bool:
    return path.suffix.lower() in INPUT_SUFFIXES and not path.name.startswith(".")


def find_inputs(
    inputs: Iterable[str | Path], exclude: Path | None = None
) -> list[tuple[Path, Path]]:
    """Return ``(input, relative)`` pairs for files, folders (recursive) and globs.

    Parameters
    ----------
    inputs : iterable of str or Path
        Files (taken whatever their extension), folders (searched recursively for files
        with a known input extension) or glob patterns (``**`` recurses).
    exclude : Path, optional
        A folder whose files are never taken (the batch's output folder).

    Returns
    -------
    list of (Path, Path)
        Absolute input paths, each with the relative path its output keeps: below the
        folder given, below a glob's fixed prefix, or the file's name. Each input once,
        in the order found (folders sorted).

    Raises
    ------
    InputError
        An input that names nothing.
    """
    exclude = None if exclude is None else exclude.resolve()
    found: list[tuple[Path, Path]] = []
    seen: set[Path] = set()

    def take(path: Path, relative: Path) -> None:
        resolved = path.resolve()
        if resolved in seen or _is_under(resolved, exclude):
            return
        seen.add(resolved)
        found.append((resolved, relative))

    for item in inputs:
        text = str(item)
        path = Path(text)
        if path.is_file():
            take(path, Path(path.name))
        elif path.is_dir():
            for child in sorted(path.rglob("*")):
                if child.is_file() and _known(child):
                    take(child, child.relative_to(path))
        elif _has_magic(text):
            base = _glob_base(text)
            matches = sorted(Path(m) for m in glob.glob(text, recursive=True))
            for match in matches:
                if match.is_file() and _known(match):
                    try:
                        relative = match.relative_to(base)
                    except ValueError:
                        relative = Path(match.name)
                    take(match, relative)
        else:
            raise InputError(f"{text}: no such file or folder")
    return found


def output_for(relative: Path, out_dir: Path, suffix: str) -> Path:
    """Return the output path of an input with relative path `relative`."""
    return (out_dir / relative).with_suffix(suffix)


def parts_from_inputs(
    inputs: Sequence[str | Path],
    out_dir: Path,
    options: Mapping[str, Any],
    suffix: str = ".step",
) -> list[Part]:
    """Return the parts of files, folders and globs, each output under `out_dir`.

    Outputs keep the input's relative path with `suffix` for its extension; inputs that
    would collide (``a.stl`` and ``a.step`` in one folder) keep their extension too
    (``a.stl.step``, ``a.step.step``).
    """
    out_dir = out_dir.resolve()
    found = find_inputs(inputs, exclude=out_dir)
    targets = [output_for(relative, out_dir, suffix) for _, relative in found]
    counts: dict[Path, int] = {}
    for target in targets:
        counts[target] = counts.get(target, 0) + 1
    parts = []
    for (path, relative), target in zip(found, targets):
        if counts[target] > 1:
            target = out_dir / relative.parent / (relative.name + suffix)
        parts.append(Part(path, target, dict(options)))
    _check_unique(parts)
    return parts


def read_manifest(
    manifest: str | Path, out_dir: Path, options: Mapping[str, Any], suffix: str = ".step"
) -> list[Part]:
    """Return the parts a manifest lists.

    Parameters
    ----------
    manifest : str or Path
        A ``.csv`` file with a header: ``input`` (required; relative paths are relative to
        the manifest's folder), ``output`` (optional; relative paths are relative to
        `out_dir`; empty: the input's path relative to the manifest's folder, under
        `out_dir`, with `suffix`) and any `simplify` option (``pitch``,
        ``resolution``, ``thickness``, ``fill``, ``max_memory``, ``convex``, ``largest``,
        ``min_volume``, ``threshold``, ``shape``, ``dtype``); an empty cell takes the
        batch's option.
    out_dir : Path
        The batch's output folder.
    options : mapping
        The batch's canonical options.
    suffix : str
        Extension of default outputs.

    Raises
    ------
    InputError
        A missing file or ``input`` column, an unknown column, a bad value, a missing
        input file or two rows with one output.
    """
    manifest = Path(manifest)
    if manifest.suffix.lower() != ".csv":
        raise InputError(f"{manifest}: a manifest is a .csv file")
    if not manifest.is_file():
        raise InputError(f"{manifest}: no such file")
    out_dir = out_dir.resolve()
    with open(manifest, newline="", encoding="utf-8-sig") as stream:
        reader = csv.DictReader(stream)
        columns = [c.strip() for c in (reader.fieldnames or [])]
        if "input" not in columns:
            raise InputError(f"{manifest}: the header has no 'input' column")
        unknown = [c for c in columns if c not in ("input", "output") and c not in _ALIASES]
        if unknown:
            raise InputError(
                f"{manifest}: unknown column {unknown[0]!r}; expected input, output or one "
                "of " + ", ".join(sorted(DEFAULT_OPTIONS))
            )
        parts = []
        for number, raw in enumerate(reader, start=2):
            row = {(k or "").strip(): (v or "").strip() for k, v in raw.items()}
            where = f"{manifest}, line {number}"
            if not row.get("input"):
                raise InputError(f"{where}: empty input")
            path = Path(row["input"])
            if not path.is_absolute():
                path = manifest.parent / path
            if not path.is_file():
                raise InputError(f"{where}: {row['input']}: no such file")
            path = path.resolve()
            output = row.get("output") or ""
            if output:
                target = Path(output)
                target = target if target.is_absolute() else out_dir / target
                if target.suffix.lower() not in OUTPUT_SUFFIXES:
                    raise InputError(
                        f"{where}: {output}: unknown output extension; expected one of "
                        + " ".join(OUTPUT_SUFFIXES)
                    )
            else:
                base = manifest.parent.resolve()
                relative = path.relative_to(base) if _is_under(path, base) else Path(path.name)
                target = output_for(relative, out_dir, suffix)
            extra = {k: v for k, v in row.items() if k not in ("input", "output")}
            try:
                part_options = normalise_options(extra, options)
            except InputError as err:
                raise InputError(f"{where}: {err}") from None
            parts.append(Part(path, target.resolve(), part_options))
    if not parts:
        raise InputError(f"{manifest}: no rows")
    _check_unique(parts, str(manifest))
    return parts


def _check_unique(parts: Sequence[Part], source: str = "inputs") -> None:
    outputs: dict[Path, Path] = {}
    for part in parts:
        if part.output in outputs:
            raise InputError(
                f"{source}: {outputs[part.output]} and {part.input} would both be written "
                f"to {part.output}"
            )
        outputs[part.output] = part.input


def relative_name(path: Path, root: Path) -> str:
    """Return `path` relative to `root` if it lies below it, else the path itself."""
    try:
        return os.fspath(path.relative_to(root))
    except ValueError:
        return os.fspath(path)
