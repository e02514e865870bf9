"""``facetize freecad install | uninstall``: the workbench in the user's FreeCAD.

``install`` makes ``<Mod>/facetize/`` in the user's FreeCAD Mod folder with the Addon
(``Init.py``, ``InitGui.py``, ``package.xml``, ``facetize_workbench/``) and the
``facetize`` package itself (Python code and the compiled core), as symbolic links to
this installation or as copies. FreeCAD puts ``<Mod>/facetize`` on its ``sys.path``, so
``import facetize`` works in FreeCAD with FreeCAD's own Python and numpy: nothing else of
this environment (its numpy, cadquery, OCP) becomes visible there. The core is built for
the stable ABI (abi3, Python >= 3.9), so one build loads in both Pythons.

FreeCAD 0.20 and later read ``$XDG_DATA_HOME/FreeCAD/Mod`` (``~/.local/share/FreeCAD/Mod``);
older releases read ``~/.FreeCAD/Mod``. When ``freecadcmd`` is on the ``PATH`` it is
asked for its folder (``FreeCAD.getUserAppDataDir()``), so what it says wins.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from ._version import __version__
from .errors import InputError, OutputError

#: The folder made inside the Mod folder (FreeCAD names the Addon after it).
ADDON = "facetize"
#: The file that marks a folder as made by `install` (uninstall removes only those).
MARKER = ".facetize-install.json"
#: What of the workbench source goes into the Addon folder.
WORKBENCH_ENTRIES = ("Init.py", "InitGui.py", "package.xml", "facetize_workbench")
#: Names left out of copies.
IGNORED = shutil.ignore_patterns("__pycache__", "*.pyc", ".pytest_cache")
#: Seconds allowed for asking freecadcmd.
FREECADCMD_TIMEOUT = 60


def package_dir() -> Path:
    """Return the folder of this ``facetize`` package."""
    return Path(__file__).resolve().parent


def _is_workbench(folder: Path) -> bool:
    return (folder / "InitGui.py").is_file() and (folder / "facetize_workbench").is_dir()


def _checkout_of(folder: Path) -> Optional[Path]:
    """Return ``folder/workbench`` if `folder` is a facetize source tree, else None."""
    project = folder / "pyproject.toml"
    try:
        named = project.is_file() and 'name = "facetize"' in project.read_text()
    except OSError:
        named = False
    return folder / "workbench" if named and _is_workbench(folder / "workbench") else None


def workbench_dir(given: Optional[Path] = None) -> Path:
    """Return the workbench sources (the Addon folder ``workbench/`` of a checkout).

    Looked for, in order: `given` (``--workbench``), ``$FACETIZE_WORKBENCH``, beside the
    package (an editable install: ``pipeline/`` and ``workbench/`` side by side), and the
    current folder when it is a facetize source tree (``pip install .`` from a clone).

    Raises
    ------
    InputError
        When none of them holds the workbench.
    """
    if given is not None or os.environ.get("FACETIZE_WORKBENCH"):
        folder = Path(given or os.environ["FACETIZE_WORKBENCH"]).expanduser().resolve()
        if not _is_workbench(folder):
            raise InputError(f"{folder}: not the facetize workbench (no InitGui.py)")
        return folder
    for candidate in (package_dir() / "_workbench", package_dir().parents[1] / "workbench"):
        if _is_workbench(candidate):
            return candidate.resolve()
    here = _checkout_of(Path.cwd())
    if here is not None:
        return here.resolve()
    raise InputError(
        f"{package_dir()}: the FreeCAD workbench sources are not installed with this "
        "facetize; run this from a clone of facetize (or give --workbench DIR, the "
        "clone's workbench/ folder)"
    )


def _clean_environment() -> dict[str, str]:
    """Return this process's environment without what would steer FreeCAD's Python."""
    env = dict(os.environ)
    for name in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "VIRTUAL_ENV", "PYTHONNOUSERSITE"):
        env.pop(name, None)
    return env


def freecadcmd() -> Optional[str]:
    """Return the path of ``freecadcmd`` (or ``FreeCADCmd``), or None if not found."""
    for name in ("freecadcmd", "FreeCADCmd", "freecadcmd-daily"):
        found = shutil.which(name)
        if found:
            return found
    return None


def ask_freecad(code: str, executable: Optional[str] = None) -> Optional[str]:
    """Run `code` in ``freecadcmd`` and return the text it printed after ``@@``, or None.

    The code must print one line starting with ``@@``.
    """
    executable = executable or freecadcmd()
    if executable is None:
        return None
    try:
        done = subprocess.run(
            [executable, "-c", code],
            capture_output=True,
            text=True,
            timeout=FREECADCMD_TIMEOUT,
            env=_clean_environment(),
            stdin=subprocess.DEVNULL,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    for line in done.stdout.splitlines():
        if line.startswith("@@"):
            return line[2:].strip()
    return None


def default_mod_dir() -> Path:
    """Return the Mod folder FreeCAD reads, by FreeCAD's own rules when it is not running.

    0.20 and later: ``$XDG_DATA_HOME/FreeCAD/Mod`` (default ``~/.local/share``), unless
    only a legacy ``~/.FreeCAD`` exists (FreeCAD before 0.20).
    """
    home = Path.home()
    data = Path(os.environ.get("XDG_DATA_HOME") or home / ".local" / "share") / "FreeCAD"
    legacy = home / ".FreeCAD"
    if legacy.is_dir() and not data.exists():
        return legacy / "Mod"
    return data / "Mod"


def find_mod_dir(ask: bool = True) -> Path:
    """Return the user's FreeCAD Mod folder.

    Parameters
    ----------
    ask : bool, default True
        Ask ``freecadcmd`` (``FreeCAD.getUserAppDataDir()``) when it is on the PATH; else,
        or when that fails, follow FreeCAD's rules (`default_mod_dir`).
    """
    if ask:
        answer = ask_freecad("import FreeCAD; print('@@' + FreeCAD.getUserAppDataDir())")
        if answer:
            return Path(answer) / "Mod"
    return default_mod_dir()


@dataclass(frozen=True)
class Installed:
    """What `install` did.

    Attributes
    ----------
    target : Path
        The Addon folder (``<Mod>/facetize``).
    mode : str
        ``"link"`` or ``"copy"``.
    check : str or None
        What FreeCAD said when it imported the workbench (None without ``freecadcmd``).
    """

    target: Path
    mode: str
    check: Optional[str]


def _is_ours(target: Path) -> bool:
    return (target / MARKER).is_file()


def _remove(target: Path) -> None:
    if target.is_symlink() or target.is_file():
        target.unlink()
    elif target.is_dir():
        shutil.rmtree(target)


def _place(source: Path, destination: Path, copy: bool) -> None:
    if not copy:
        destination.symlink_to(source, target_is_directory=source.is_dir())
    elif source.is_dir():
        shutil.copytree(source, destination, ignore=IGNORED)
    else:
        shutil.copy2(source, destination)


def check_in_freecad(executable: Optional[str] = None) -> Optional[str]:
    """Import the workbench and the core in ``freecadcmd``; return what it reports.

    Returns
    -------
    str or None
        e.g. ``"FreeCAD 0.20.2, Python 3.11.2, numpy 1.24.2 (/usr/lib/python3/...),
        facetize 0.1.0 (...)"``, an ``"error: ..."`` line, or None without freecadcmd.
    """
    code = (
        "import sys, FreeCAD\n"
        "try:\n"
        "    import numpy, facetize, facetize._core, facetize_workbench\n"
        "    v = '.'.join(FreeCAD.Version()[:3])\n"
        "    print('@@FreeCAD %s, Python %s, numpy %s (%s), facetize %s (%s)' % (v,"
        " sys.version.split()[0], numpy.__version__, numpy.__file__, facetize.__version__,"
        " facetize.__file__))\n"
        "except Exception as e:\n"
        "    print('@@error: %s: %s' % (type(e).__name__, e))\n"
    )
    return ask_freecad(code, executable)


def install(
    mod_dir: Optional[Path] = None,
    copy: bool = False,
    check: bool = True,
    workbench: Optional[Path] = None,
) -> Installed:
    """Install the workbench and the ``facetize`` package into FreeCAD's Mod folder.

    Parameters
    ----------
    mod_dir : Path, optional
        The Mod folder (default: the one FreeCAD reads, see `find_mod_dir`).
    copy : bool, default False
        Copy the files instead of linking them (links follow a ``pip install -e`` tree;
        copies survive its removal, and are needed where links are not allowed).
    check : bool, default True
        Then import the workbench in ``freecadcmd`` (if found) and report what it found.
    workbench : Path, optional
        The workbench sources (default: found by `workbench_dir`).

    Returns
    -------
    Installed
        Where and how, and what FreeCAD said.

    Raises
    ------
    InputError
        When the workbench sources or the compiled core are missing.
    OutputError
        When the target exists and was not made by `install`, or cannot be written.
    """
    source = workbench_dir(workbench)
    package = package_dir()
    if not any(package.glob("_core*.so")) and not any(package.glob("_core*.pyd")):
        raise InputError(f"{package}: the compiled core (_core) is missing; build it first")
    mod_dir = Path(mod_dir) if mod_dir is not None else find_mod_dir()
    target = mod_dir / ADDON
    if target.exists() or target.is_symlink():
        if not _is_ours(target):
            raise OutputError(
                f"{target}: exists and was not made by 'facetize freecad install'; "
                "remove it first (e.g. an Addon Manager copy)"
            )
        _remove(target)
    try:
        target.mkdir(parents=True)
        for name in WORKBENCH_ENTRIES:
            _place(source / name, target / name, copy)
        _place(package, target / "facetize", copy)
        record = {
            "version": __version__,
            "mode": "copy" if copy else "link",
            "workbench": str(source),
            "package": str(package),
        }
        (target / MARKER).write_text(json.dumps(record, indent=2) + "\n")
    except OSError as error:
        raise OutputError(f"{target}: could not install the workbench ({error})") from error
    report = check_in_freecad() if check else None
    return Installed(target, "copy" if copy else "link", report)


def uninstall(mod_dir: Optional[Path] = None) -> Optional[Path]:
    """Remove what `install` made; return the folder removed, or None if there was none.

    Raises
    ------
    OutputError
        When ``<Mod>/facetize`` exists but was not made by `install` (it is left alone).
    """
    mod_dir = Path(mod_dir) if mod_dir is not None else find_mod_dir()
    target = mod_dir / ADDON
    if not (target.exists() or target.is_symlink()):
        return None
    if not _is_ours(target):
        raise OutputError(f"{target}: was not made by 'facetize freecad install'; not removing it")
    try:
        _remove(target)
    except OSError as error:
        raise OutputError(f"{target}: could not remove it ({error})") from error
    return target


# --------------------------------------------------------------------------- command line


def add_parser(commands: argparse._SubParsersAction, parser_class: type) -> None:
    """Add ``freecad install | uninstall`` to the command line's subcommands."""
    freecad = commands.add_parser(
        "freecad",
        help="install the FreeCAD workbench",
        description="Install the facetize workbench into your FreeCAD (0.20 or later) "
        "Mod folder, or remove it.",
    )
    actions = freecad.add_subparsers(
        dest="freecad_command", required=True, parser_class=parser_class
    )
    install_parser = actions.add_parser(
        "install",
        help="link (or copy) the workbench and facetize into FreeCAD's Mod folder",
        description="Make <Mod>/facetize with the workbench and the facetize package, "
        "so FreeCAD (with its own Python and numpy) loads the workbench.",
    )
    install_parser.add_argument(
        "--mod-dir", metavar="DIR", help="FreeCAD's Mod folder (default: the one FreeCAD reads)"
    )
    install_parser.add_argument(
        "--copy", action="store_true", help="copy the files instead of linking them"
    )
    install_parser.add_argument(
        "--no-check", action="store_true", help="do not test the install in freecadcmd"
    )
    install_parser.add_argument(
        "--workbench",
        metavar="DIR",
        help="the workbench sources, a clone's workbench/ folder (default: beside the "
        "package, $FACETIZE_WORKBENCH, or ./workbench in a clone)",
    )
    uninstall_parser = actions.add_parser(
        "uninstall",
        help="remove what 'facetize freecad install' made",
        description="Remove <Mod>/facetize if 'facetize freecad install' made it.",
    )
    uninstall_parser.add_argument(
        "--mod-dir", metavar="DIR", help="FreeCAD's Mod folder (default: the one FreeCAD reads)"
    )


def run(args: argparse.Namespace) -> int:
    """Run ``facetize freecad ...``; return the exit status."""
    mod_dir = Path(args.mod_dir).expanduser() if args.mod_dir else None
    if args.freecad_command == "install":
        workbench = Path(args.workbench) if args.workbench else None
        done = install(mod_dir, copy=args.copy, check=not args.no_check, workbench=workbench)
        how = "copied" if done.mode == "copy" else "linked"
        print(f"{how} the facetize workbench into {done.target}")
        if done.check is None:
            if not args.no_check:
                print("freecadcmd not found: restart FreeCAD and pick the facetize workbench")
        elif done.check.startswith("error"):
            print(f"but FreeCAD could not import it: {done.check}")
            return 1
        else:
            print(f"FreeCAD loads it: {done.check}")
        return 0
    removed = uninstall(mod_dir)
    if removed is None:
        target = (mod_dir or find_mod_dir()) / ADDON
        print(f"nothing to remove: {target} does not exist")
    else:
        print(f"removed {removed}")
    return 0
