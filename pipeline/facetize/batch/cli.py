"""``facetize batch INPUTS... -o OUTDIR [simplify options] [batch options]``."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from ..errors import InputError


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``batch`` to the command line's subcommands, with `simplify`'s options."""
    from ..cli import _simplify_arguments

    parser = commands.add_parser(
        "batch",
        help="simplify many parts, on every core or on a Dask cluster",
        description="Simplify every part of INPUTS (files, folders searched recursively by "
        "extension, globs) and of --manifest, one Dask task per part, on a local cluster "
        "(one worker per core, 127.0.0.1 only) or on the cluster of --scheduler. Outputs "
        "keep their input's relative path under OUTDIR. Exit status 0 if every part was "
        "written, 1 if any failed, 2 on bad arguments.",
    )
    parser.add_argument(
        "inputs", nargs="*", metavar="INPUTS", help="files, folders or glob patterns"
    )
    parser.add_argument(
        "-o", "--output", metavar="OUTDIR", required=True, help="output folder (created)"
    )
    _simplify_arguments(parser)
    group = parser.add_argument_group("batch options")
    group.add_argument(
        "--format",
        default="step",
        choices=("step", "stp", "brep", "stl", "obj"),
        help="output format (default step)",
    )
    group.add_argument(
        "--workers",
        metavar="N",
        help="worker processes of the local cluster (default: one per core)",
    )
    group.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on an existing Dask cluster: tcp://host:port or tls://host:port "
        "(TLS settings from Dask's configuration)",
    )
    group.add_argument(
        "--manifest",
        metavar="FILE.csv",
        help="parts to do: columns input, output (optional) and any simplify option",
    )
    group.add_argument(
        "--report",
        metavar="FILE",
        help="the report, .csv or .parquet (default OUTDIR/batch-report.csv)",
    )
    group.add_argument(
        "--resume",
        action="store_true",
        help="skip parts whose output exists and whose input hash and options match the "
        "previous run",
    )
    group.add_argument(
        "--timeout", metavar="SECONDS", help="stop a part after this long (default: no limit)"
    )
    group.add_argument(
        "--retries",
        default="1",
        metavar="N",
        help="extra attempts after a timeout, a crash or a dead worker (default 1)",
    )


def _number(text: str | None, name: str, kind: type) -> float | int | None:
    if text is None:
        return None
    try:
        return kind(text)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise InputError(f"--{name} must be {what}, got {text!r}") from None


def _is_within(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder.resolve())
    except ValueError:
        return False
    return True


def run(args: argparse.Namespace) -> int:
    """Run ``facetize batch``; return 0 if every part was written, 1 if any failed."""
    from . import check_batch_options, find_parts
    from .inputs import normalise_options
    from .run import run_parts, summary

    if args.pitch is not None and args.resolution is not None:
        raise InputError("give either --pitch or --resolution, not both")
    options = normalise_options(
        {
            "pitch": args.pitch,
            "resolution": args.resolution,
            "thickness": args.thickness,
            "fill": args.fill,
            "max_memory": args.max_memory,
            "convex": args.convex,
            "largest": args.largest,
            "min_volume": args.min_volume,
            "threshold": args.threshold,
            "raw_shape": args.shape,
            "raw_dtype": args.dtype,
        }
    )
    workers = _number(args.workers, "workers", int)
    timeout = _number(args.timeout, "timeout", float)
    retries = _number(args.retries, "retries", int)
    check_batch_options(workers=workers, timeout=timeout, retries=retries)  # type: ignore[arg-type]
    if workers is not None and args.scheduler is not None:
        raise InputError("--workers applies to the local cluster, not to --scheduler")
    out_dir = Path(args.output)
    parts = find_parts(
        args.inputs, out_dir, manifest=args.manifest, suffix="." + args.format, options=options
    )
    report = Path(args.report) if args.report else out_dir / "batch-report.csv"
    if report.suffix.lower() not in (".csv", ".parquet"):
        raise InputError(f"{report}: a report is a .csv or .parquet file")
    folder = report.parent if str(report.parent) else Path(".")
    if not folder.is_dir() and not _is_within(folder, out_dir):
        raise InputError(f"{report}: the folder {str(folder)!r} does not exist")

    import distributed  # noqa: F401 - it sets its loggers' levels when imported

    for name in ("distributed", "bokeh", "tornado"):
        logging.getLogger(name).setLevel(logging.ERROR)

    def show_dashboard(link: str) -> None:
        if not args.quiet:
            print(f"facetize: Dask dashboard at {link}", file=sys.stderr)

    frame = run_parts(
        parts,
        out_dir.resolve(),
        scheduler=args.scheduler,
        workers=workers,  # type: ignore[arg-type]
        timeout=timeout,
        retries=retries,  # type: ignore[arg-type]
        resume=args.resume,
        report_path=report.resolve(),
        progress=not args.quiet,
        on_dashboard=show_dashboard,
    )
    if not args.quiet:
        print(summary(frame, report))
    return 1 if frame["status"].isin(("failed", "refused")).any() else 0
