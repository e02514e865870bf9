"""The command line: ``facetize simplify | batch | egi | demo | info | freecad``."""

from __future__ import annotations

import argparse
import atexit
import contextlib
import logging
import os
import re
import sys
import threading
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import NoReturn

from ._version import __version__
from .errors import FacetizeError, InputError
from .voxel import FILL_MODES

log = logging.getLogger("facetize")

_SIZE_UNITS = {
    "": 1,
    "b": 1,
    "k": 1e3,
    "kb": 1e3,
    "kib": 2**10,
    "m": 1e6,
    "mb": 1e6,
    "mib": 2**20,
    "g": 1e9,
    "gb": 1e9,
    "gib": 2**30,
    "t": 1e12,
    "tb": 1e12,
    "tib": 2**40,
}


def parse_size(text: str) -> int:
    """Return a memory size in bytes from text like ``2GiB``, ``512M``, ``1e9``."""
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:e[0-9]+)?)\s*([a-z]*)\s*", text.lower())
    if not match or match.group(2) not in _SIZE_UNITS:
        raise InputError(f"--max-memory: cannot read {text!r} as a size (e.g. 2GiB, 512MB)")
    size = int(float(match.group(1)) * _SIZE_UNITS[match.group(2)])
    if size <= 0:
        raise InputError(f"--max-memory: {text!r} is not a positive size")
    return size


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one `facetize: error:` line and exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"facetize: error: {message}\n")


def _volume_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options that apply to voxel volume files only."""
    parser.add_argument(
        "--threshold",
        metavar="T",
        help="volumes: a voxel is inside iff its value is >= T (default: 1 for 0/1 "
        "and bool volumes, Otsu's threshold otherwise)",
    )
    parser.add_argument(
        "--shape",
        metavar="NX,NY,NZ",
        help=".raw volumes (required): the size in voxels; the file holds x fastest, then y, z",
    )
    parser.add_argument(
        "--dtype",
        metavar="TYPE",
        help=".raw volumes: numpy voxel type, e.g. uint8 (default), uint16, int16, float32; "
        "little-endian unless it starts with '>' (e.g. >u2)",
    )


def _simplify_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of `simplify` shared with ``batch`` (all but IN, OUT, report, picture)."""
    parser.add_argument(
        "--pitch",
        metavar="P",
        help="voxel edge length, in model units (exclusive with --resolution); for "
        "volumes, the voxel size when the file gives none (default 1)",
    )
    parser.add_argument(
        "--resolution", metavar="N", help="voxels along the largest extent (default 128)"
    )
    parser.add_argument(
        "--thickness",
        default="1",
        metavar="P/Q",
        help="plane thickness as a multiple of the naive one: 1, 2, 3/2 "
        "(default 1; 2 for scans with surface noise of about a quarter voxel)",
    )
    parser.add_argument(
        "--fill",
        choices=FILL_MODES,
        default="auto",
        help="meshes and B-reps: 'parity' (closed meshes, exact), 'winding' (generalised "
        "winding number >= 1/2: scans with holes, soups, overlapping shells) or 'auto' "
        "(parity if the mesh is closed, else winding; default)",
    )
    _volume_arguments(parser)
    parser.add_argument(
        "--largest",
        action="store_true",
        help="volumes: keep only the largest 26-connected component of set voxels",
    )
    parser.add_argument(
        "--min-volume",
        metavar="V",
        help="volumes: remove set components and fill cavities below V (units cubed)",
    )
    parser.add_argument(
        "--max-memory",
        default="2GiB",
        metavar="SIZE",
        help="memory allowed for the voxel grid (default 2GiB)",
    )
    parser.add_argument(
        "--convex",
        action="store_true",
        help="write the convex polyhedron with the same EGI (face normals and areas) as "
        "the planar model instead",
    )
    parser.add_argument(
        "-q", "--quiet", action="store_true", help="no progress bar and no summary"
    )


#: The commands whose parser is built here; the others' parsers live in their own modules.
_OWN_COMMANDS = ("simplify", "egi", "demo", "info")


def _parser(command: str | None = None) -> argparse.ArgumentParser:
    """Return the command line's parser; with one of `_OWN_COMMANDS`, without the others.

    Only the chosen command's parser reads the arguments after its name, so the
    ``freecad``, ``batch`` and ``radiographs`` parsers (and their modules, 25 ms from cached
    bytecode, most of it `facetize.tomography` importing all its stages) are needed only
    for themselves and for the top-level help and errors (a `command` that is None or not
    one of these).
    """
    parser = _Parser(
        prog="facetize",
        description="Turn solids, meshes and voxel scans into light, exact, planar CAD parts.",
    )
    parser.add_argument("--version", action="version", version=f"facetize {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    simplify = commands.add_parser(
        "simplify",
        help="replace a part by a planar solid",
        description="Voxelise IN, segment its surface into exact digital planes and write "
        "one planar face per plane to OUT.",
    )
    simplify.add_argument(
        "input",
        metavar="IN",
        help="part: .step .stp .iges .igs .brep .stl .obj .ply .off, "
        "or voxels: .npy .vol .raw .nrrd .nhdr",
    )
    simplify.add_argument(
        "-o", "--output", metavar="OUT", required=True, help="result: .step .stp .brep .stl .obj"
    )
    _simplify_arguments(simplify)
    simplify.add_argument("--report", metavar="FILE.json", help="write the report as JSON")
    simplify.add_argument(
        "--picture", metavar="FILE.png", help="render input and result side by side"
    )

    egi = commands.add_parser(
        "egi",
        help="build the convex polyhedron of given face normals and areas",
        description="Rebuild the convex polyhedron whose faces have the given outward "
        "normals and areas (its extended Gaussian image; Minkowski's problem) and write it "
        "to OUT.",
    )
    egi.add_argument(
        "input",
        metavar="IN",
        help='.csv with a header nx,ny,nz,area, or .json: [{"normal": [..], "area": ..}] '
        'or {"normals": [[..]], "areas": [..]}',
    )
    egi.add_argument(
        "-o", "--output", metavar="OUT", required=True, help="result: .step .stp .brep .stl .obj"
    )
    egi.add_argument(
        "--method",
        choices=("newton", "convex"),
        default="newton",
        help="'newton' (Newton on V^(1/3) with the explicit Hessian; default) or 'convex' "
        "(L-BFGS-B on the convex formulation, then Newton-Krylov)",
    )
    egi.add_argument(
        "--merge-duplicates",
        action="store_true",
        help="sum the areas of rows with the same normal instead of refusing them",
    )
    egi.add_argument("--report", metavar="FILE.json", help="write the report as JSON")
    egi.add_argument("-q", "--quiet", action="store_true", help="no summary")

    demo = commands.add_parser(
        "demo",
        help="simplify a built-in sample bracket",
        description="Build a rotated bracket with a pocket and a chamfer, simplify it and "
        "write demo-input.step, demo-facets.step, demo-report.json and demo.png.",
    )
    demo.add_argument(
        "-o",
        "--output",
        default="facetize-demo",
        metavar="DIR",
        help="directory for the files (default ./facetize-demo)",
    )
    demo.add_argument(
        "--resolution",
        default="128",
        metavar="N",
        help="voxels along the largest extent (default 128)",
    )
    demo.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    info = commands.add_parser(
        "info",
        help="describe a part or voxel file",
        description="Print what IN is: kind, bounding box, faces or "
        "triangles, volume, closed or not; for voxel volumes also the shape, dtype, value "
        "range, threshold and how it was chosen, pitch and where it came from.",
    )
    info.add_argument("input", metavar="IN")
    info.add_argument(
        "--pitch", metavar="P", help="volumes: the voxel size when the file gives none"
    )
    _volume_arguments(info)

    if command in _OWN_COMMANDS:
        return parser

    from .freecad_setup import add_parser as add_freecad_parser

    add_freecad_parser(commands, _Parser)

    from .batch.cli import add_parser as add_batch_parser

    add_batch_parser(commands)

    from .tomography.cli import add_parser as add_radiographs_parser

    add_radiographs_parser(commands)
    return parser


def _resolution(text: str | None) -> int | None:
    if text is None:
        return None
    try:
        return int(text)
    except ValueError:
        raise InputError(f"resolution must be an integer >= 4, got {text!r}") from None


def _pitch(text: str | None) -> float | None:
    if text is None:
        return None
    try:
        return float(text)
    except ValueError:
        raise InputError(f"pitch must be a positive finite number, got {text!r}") from None


def _min_volume(text: str | None) -> float | None:
    if text is None:
        return None
    from .ct import check_min_volume

    return check_min_volume(text)


def _threshold(text: str | None) -> float | None:
    if text is None:
        return None
    from .io import check_threshold

    return check_threshold(text)


def _volume_options(args: argparse.Namespace) -> dict[str, object]:
    """Return the volume keyword arguments of `args`, checked."""
    from .io import parse_raw_shape

    return {
        "threshold": _threshold(args.threshold),
        "raw_shape": None if args.shape is None else parse_raw_shape(args.shape),
        "raw_dtype": args.dtype,
    }


def summary_table(report: dict) -> str:
    """Return a short, human-readable table of a run's report."""
    rows = [
        ("input", str(report["input"])),
        ("faces in", "-" if report.get("faces_in") is None else str(report["faces_in"])),
        ("faces out", str(report["faces"])),
        ("segments", str(report["segments"])),
        ("grid", " x ".join(map(str, report["grid_shape"])) + f" (pitch {report['pitch']:.4g})"),
        *_threshold_rows(report),
        *([("fill", report["fill"])] if report.get("fill") else []),
        ("volume error", f"{100 * report['volume_error']:.3f} %"),
        ("distance bound", _bound(report)),
        *_ct_rows(report),
        *_topology_rows(report),
        ("valid, closed", f"{report['valid']}, {report['closed']}"),
        ("time", f"{report['total_seconds']:.2f} s"),
    ]
    width = max(len(name) for name, _ in rows)
    return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)


def _topology_rows(report: dict) -> list[tuple[str, str]]:
    if "genus" not in report:
        return []

    def shells(count: int, genus: int) -> str:
        return f"{count} shell{'s' if count != 1 else ''}, genus {genus}"

    found = shells(report["shells"], report["genus"])
    voxels = shells(report["voxel_shells"], report["voxel_genus"])
    note = "as the voxels" if report["topology_kept"] else "voxels: " + voxels
    lost = report.get("components_lost", 0)
    if lost:
        note += f"; {lost} of their components without a shell"
    return [("topology", f"{found} ({note})")]


def _bound(report: dict) -> str:
    if report.get("distance_bound") is None:
        return "- (convex proxy)" if report.get("convex") else "-"
    return f"{report['distance_bound']:.4g} model units"


def _ct_rows(report: dict) -> list[tuple[str, str]]:
    rows = []
    if report.get("resampling"):
        spacing = " x ".join(f"{s:g}" for s in report["spacing"])
        rows.append(("resampled", f"from spacing {spacing} (linear)"))
    if "cleaning" in report:
        rows.append(
            (
                "cleaned",
                f"{report['components_removed']} components, {report['speckles_removed']} "
                f"speckles removed, {report['cavities_filled']} cavities filled",
            )
        )
    if "l1_voxels" in report:
        rows.append(
            ("L1 distance", f"{report['l1_voxels']} voxels ({100 * report['l1_fraction']:.3f} %)")
        )
    return rows


def _threshold_rows(report: dict) -> list[tuple[str, str]]:
    if report.get("threshold_method") is None:
        return []
    return [("threshold", f">= {report['threshold']:.6g} ({report['threshold_method']})")]


def _simplify(args: argparse.Namespace) -> int:
    from .export import check_output_path, write_result
    from .simplify import simplify

    output = check_output_path(args.output)
    report_path = check_output_path(args.report, (".json",)) if args.report else None
    picture_path = check_output_path(args.picture, (".png",)) if args.picture else None
    try:
        if args.pitch is not None and args.resolution is not None:
            raise InputError("give either --pitch or --resolution, not both")
        pitch = _pitch(args.pitch)
        resolution = _resolution(args.resolution)
        max_memory = parse_size(args.max_memory)
        volume_options = _volume_options(args)
        min_volume = _min_volume(args.min_volume)
    except InputError as err:
        raise InputError(f"{args.input}: {err}") from None
    with _warnings_to_stderr(args.input):
        result = simplify(
            args.input,
            pitch=pitch,
            resolution=resolution,
            thickness=args.thickness,
            max_memory=max_memory,
            fill=args.fill,
            progress=not args.quiet,
            convex=args.convex,
            largest=args.largest,
            min_volume=min_volume,
            **volume_options,
        )
    write_result(result, output, report_path=report_path, picture_path=picture_path)
    if not args.quiet:
        print(summary_table(result.report))
    return 0


@contextlib.contextmanager
def _warnings_to_stderr(name: object) -> Iterator[None]:
    """Print the warnings raised inside as ``facetize: warning: <name>: <message>``."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield
        finally:
            # A stage that runs twice (the facet stage's repair) warns twice: say it once.
            for message in dict.fromkeys(str(warning.message) for warning in caught):
                print(f"facetize: warning: {name}: {message}", file=sys.stderr)


def _egi(args: argparse.Namespace) -> int:
    from .egi.cli import egi_result, egi_summary
    from .export import check_output_path, write_result

    output = check_output_path(args.output)
    report_path = check_output_path(args.report, (".json",)) if args.report else None
    with _warnings_to_stderr(args.input):
        result = egi_result(args.input, method=args.method, merge=args.merge_duplicates)
    write_result(result, output, report_path=report_path)
    if not args.quiet:
        print(egi_summary(result.report))
    return 0


def _demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    report = run_demo(
        Path(args.output), resolution=_resolution(args.resolution), progress=not args.quiet
    )
    print(summary_table(report))
    print(f"wrote {args.output}/demo-input.step, demo-facets.step, demo-report.json, demo.png")
    return 0


def _info(args: argparse.Namespace) -> int:
    from .io import describe

    try:
        options = {"pitch": _pitch(args.pitch), **_volume_options(args)}
    except InputError as err:
        raise InputError(f"{args.input}: {err}") from None
    info = describe(args.input, **options)
    width = max(len(key) for key in info)
    for key, value in info.items():
        print(f"{key:<{width}} {value}")
    return 0


def _freecad(args: argparse.Namespace) -> int:
    from .freecad_setup import run

    return run(args)


def _batch(args: argparse.Namespace) -> int:
    from .batch.cli import run

    return run(args)


def _radiographs(args: argparse.Namespace) -> int:
    from .tomography.cli import run

    return run(args)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status (0 ok, 1 a batch part failed, 2 bad input)."""
    logging.basicConfig(level=logging.WARNING, format="facetize: %(levelname)s: %(message)s")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser(argv[0] if argv else None).parse_args(argv)
    handlers = {
        "simplify": _simplify,
        "egi": _egi,
        "demo": _demo,
        "info": _info,
        "freecad": _freecad,
        "radiographs": _radiographs,
        "batch": _batch,
    }
    try:
        return handlers[args.command](args)
    except FacetizeError as err:
        print(f"facetize: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("facetize: interrupted", file=sys.stderr)
        return 130


def run(argv: Sequence[str] | None = None) -> NoReturn:
    """Run the command line as a program (``facetize``, ``python -m facetize``) and exit.

    `main` does the work and returns the status (for calls in a running program); this
    then leaves the process at once, without the interpreter's teardown.
    """
    status = main(argv)
    # Why not sys.exit(status): once OCP (cadquery-ocp's one giant extension module) is
    # imported, the interpreter's normal exit spends 0.6-0.9 s tearing down its thousands of
    # types and OpenCascade's static objects, a fifth of a `facetize simplify`. By now the
    # command is over and its files are written, closed and renamed (`export.write_result`,
    # `batch` closes its Dask cluster and client before returning). So do the part of the
    # exit that matters, the atexit handlers (logging's flush, multiprocessing's, Dask's,
    # pyvista's and temporary directories' clean-up) and flushing stdout and stderr, then
    # end the process with os._exit. While another non-daemon thread still runs, exit the
    # normal way, which waits for it.
    main_thread = threading.main_thread()
    if any(not t.daemon for t in threading.enumerate() if t is not main_thread):
        sys.exit(status)
    atexit._run_exitfuncs()
    _exit_now(status)


def _exit_now(status: int) -> NoReturn:
    """Flush stdout and stderr and end the process with `status`, as the interpreter would.

    Like the interpreter's exit, a stream that cannot be flushed (stdout into a closed
    pipe or onto a full disk) makes the status 120.
    """
    for stream in (sys.stdout, sys.stderr):
        if stream is None or getattr(stream, "closed", False):
            continue
        try:
            stream.flush()
        except (OSError, ValueError) as err:
            status = 120
            with contextlib.suppress(OSError, ValueError):
                os.write(2, f"facetize: error: cannot write {stream.name}: {err}\n".encode())
    os._exit(status)


if __name__ == "__main__":
    run()
