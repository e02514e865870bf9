"""Batch simplification of many parts, on every core of one machine or on a Dask cluster.

``facetize.batch(inputs, out_dir, ...)`` (this module is callable: it is the function
`batch`) finds the parts, runs one Dask task per part and returns the report as a pandas
DataFrame. Importing this package imports neither Dask nor pandas; running a batch does.
"""

from __future__ import annotations

import sys
import types
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Union

from ..errors import InputError

if TYPE_CHECKING:
    import pandas as pd
    from distributed import Client

Inputs = Union[str, Path, Sequence[Union[str, Path]]]


def batch(
    inputs: Inputs,
    out_dir: str | Path,
    *,
    client: Client | None = None,
    manifest: str | Path | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    timeout: float | None = None,
    retries: int = 1,
    resume: bool = False,
    report: str | Path | None = None,
    suffix: str = ".step",
    progress: bool = True,
    **options: Any,
) -> pd.DataFrame:
    """Simplify many parts, one Dask task each, and return the report.

    Parameters
    ----------
    inputs : str or Path or sequence of them
        Files, folders (searched recursively for known extensions) or glob patterns;
        may be empty when `manifest` is given.
    out_dir : str or Path
        Output folder (created); each output keeps its input's path relative to the
        folder or glob it was found under, with the extension `suffix`.
    client : distributed.Client, optional
        Run on this client's cluster (left open). Default: a `LocalCluster` on
        127.0.0.1 with one single-threaded worker process per core (`workers`), or the
        cluster of `scheduler`.
    manifest : str or Path, optional
        A ``.csv`` listing ``input``, optional ``output`` and per-part options (see
        `facetize.batch.inputs.read_manifest`).
    scheduler : str, optional
        Address of a running Dask scheduler, ``tcp://host:port`` or ``tls://host:port``
        (security from Dask's configuration).
    workers : int, optional
        Worker processes of the local cluster (default: one per core).
    timeout : float, optional
        Seconds a part may run; it is then stopped (its process killed) and failed.
    retries : int, default 1
        Extra attempts of a part after a timeout, a crash, or (local cluster) the death
        of its worker.
    resume : bool, default False
        Skip parts whose output exists and whose input bytes (SHA-256) and options match
        an ``ok`` row of the previous run.
    report : str or Path, optional
        Also write the report to this ``.csv`` or ``.parquet`` file.
    suffix : str, default ".step"
        Output extension: ``.step``, ``.stp``, ``.brep``, ``.stl`` or ``.obj``.
    progress : bool, default True
        A progress bar on stderr when it is a terminal.
    **options
        `simplify` options for every part: ``pitch``, ``resolution``, ``thickness``,
        ``max_memory`` (bytes or a size like ``"2GiB"``; also sets the local workers'
        memory limit), ``fill``, ``convex``, ``largest``, ``min_volume``,
        ``threshold``, ``raw_shape``, ``raw_dtype``.

    Returns
    -------
    pandas.DataFrame
        One row per part: ``input``, ``output``, ``status`` (``ok``, ``skipped``,
        ``failed``, ``refused``), ``error``, ``error_type``, ``seconds``,
        ``peak_memory`` (bytes), ``worker``, ``attempts``, ``input_sha256``, ``options``
        (JSON), then every key of the `simplify` report (lists and dicts as JSON).

    Raises
    ------
    InputError
        No parts found, a bad option or manifest, an output folder that is a file.
    """
    from .inputs import normalise_options
    from .run import run_parts

    parts = find_parts(
        inputs, out_dir, manifest=manifest, suffix=suffix, options=normalise_options(options)
    )
    check_batch_options(workers=workers, timeout=timeout, retries=retries)
    report_path = _report_path(report, Path(out_dir))
    return run_parts(
        parts,
        Path(out_dir).resolve(),
        client=client,
        scheduler=scheduler,
        workers=workers,
        timeout=timeout,
        retries=retries,
        resume=resume,
        report_path=report_path,
        progress=progress,
    )


def find_parts(
    inputs: Inputs,
    out_dir: str | Path,
    *,
    manifest: str | Path | None,
    suffix: str,
    options: dict[str, Any],
) -> list:
    """Return the `Part` list of `inputs` and `manifest`, checking the output folder."""
    from ..io import OUTPUT_SUFFIXES
    from .inputs import parts_from_inputs, read_manifest

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: the output folder is a file")
    suffix = suffix if suffix.startswith(".") else "." + suffix
    if suffix.lower() not in OUTPUT_SUFFIXES:
        raise InputError(
            f"unknown output extension {suffix!r}; expected one of " + " ".join(OUTPUT_SUFFIXES)
        )
    items = [inputs] if isinstance(inputs, (str, Path)) else list(inputs)
    parts = parts_from_inputs(items, out, options, suffix) if items else []
    if manifest is not None:
        listed = read_manifest(manifest, out, options, suffix)
        known = {part.output for part in parts}
        parts += [part for part in listed if part.output not in known]
    if not parts:
        raise InputError("no input found (give files, folders, globs or --manifest)")
    return parts


def check_batch_options(*, workers: int | None, timeout: float | None, retries: int) -> None:
    """Raise `InputError` for a bad worker count, timeout or retry count."""
    if workers is not None and (isinstance(workers, bool) or int(workers) < 1):
        raise InputError(f"workers must be at least 1, got {workers!r}")
    if timeout is not None and not (float(timeout) > 0):
        raise InputError(f"timeout must be a positive number of seconds, got {timeout!r}")
    if isinstance(retries, bool) or int(retries) < 0:
        raise InputError(f"retries must be 0 or more, got {retries!r}")


def _report_path(report: str | Path | None, out_dir: Path) -> Path | None:
    if report is None:
        return None
    path = Path(report)
    if path.suffix.lower() not in (".csv", ".parquet"):
        raise InputError(f"{path}: a report is a .csv or .parquet file")
    parent = path.parent if str(path.parent) else Path(".")
    try:
        parent.resolve().relative_to(out_dir.resolve())
    except ValueError:
        if not parent.is_dir():
            raise InputError(f"{path}: the folder {str(parent)!r} does not exist") from None
    return path.resolve()


class _CallableModule(types.ModuleType):
    """The package as a module callable as `batch`: ``facetize.batch(...)`` runs a batch."""

    def __call__(self, *args: Any, **kwargs: Any) -> pd.DataFrame:
        return batch(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule

__all__ = ["batch", "check_batch_options", "find_parts"]
