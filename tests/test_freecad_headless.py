"""The FreeCAD workbench without GUI: freecadcmd in its own process, a temporary HOME.

Each scenario is a script run by ``freecadcmd`` (FreeCAD's own Python and numpy), with
the workbench installed by ``facetize freecad install`` into the temporary HOME's Mod
folder; the script writes what it saw as JSON, and the tests check that. FreeCAD is
required (CI installs Debian's ``freecad``): nothing here is skipped.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: Where FreeCAD 0.20 (Debian) reads user Addons, relative to HOME.
MOD_DIR = Path(".local") / "share" / "FreeCAD" / "Mod"
FREECAD_TIMEOUT = 300

PRELUDE = """\
import json, os, sys, traceback
import FreeCAD as App
RESULT = {result!r}
out = {{}}

def save():
    with open(RESULT, "w") as handle:
        json.dump(out, handle, indent=1, default=str)

def error_of(call, *args, **kwargs):
    try:
        call(*args, **kwargs)
    except Exception as error:
        return [type(error).__name__, str(error)]
    return None

"""

EPILOGUE = """
try:
    main()
except BaseException:
    out["exception"] = traceback.format_exc()
save()
"""


def freecadcmd() -> str:
    found = shutil.which("freecadcmd") or shutil.which("FreeCADCmd")
    if found is None:
        pytest.fail(
            "freecadcmd not found: install Debian's freecad (./scripts/test does, as root)"
        )
    return found


def freecad_env(home: Path) -> dict[str, str]:
    """A clean environment: FreeCAD's own Python, nothing of this one (no PYTHONPATH)."""
    return {
        "HOME": str(home),
        "PATH": "/usr/local/bin:/usr/bin:/bin",
        "LANG": "C.UTF-8",
        "QTWEBENGINE_CHROMIUM_FLAGS": "--no-sandbox",
    }


def facetize_cli(*args: str, home: Path) -> subprocess.CompletedProcess:
    """Run ``python -m facetize ARGS`` in the clone, HOME set to `home`.

    From the clone's root, so the workbench is found also when facetize is installed
    without it (``pip install .``, as ./scripts/test does).
    """
    env = {k: v for k, v in os.environ.items() if not k.startswith("XDG_")}
    env["HOME"] = str(home)
    env.pop("FACETIZE_WORKBENCH", None)
    return subprocess.run(
        [sys.executable, "-m", "facetize", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=FREECAD_TIMEOUT,
        cwd=REPO,
    )


def install_workbench(home: Path) -> Path:
    """Install the workbench for `home` with the CLI; return the Addon folder."""
    home.mkdir(parents=True, exist_ok=True)
    done = facetize_cli("freecad", "install", "--no-check", home=home)
    assert done.returncode == 0, done.stdout + done.stderr
    target = home / MOD_DIR / "facetize"
    assert (target / "InitGui.py").exists(), done.stdout
    return target


def script_text(body: str, result: Path, gui: bool = False) -> str:
    text = PRELUDE.format(result=str(result)) + textwrap.dedent(body) + EPILOGUE
    if gui:
        text += "os._exit(0)\n"
    return text


def run_script(
    body: str, home: Path, work: Path, *, gui: bool = False, name: str = "scenario"
) -> dict:
    """Run `body` (defining ``main()``, filling ``out``) in FreeCAD; return ``out``."""
    work.mkdir(parents=True, exist_ok=True)
    result = work / f"{name}.json"
    script = work / f"{name}.py"
    script.write_text(script_text(body, result, gui))
    if gui:
        command = [
            "xvfb-run",
            "-a",
            "-s",
            "-screen 0 1280x800x24",
            "freecad",
            str(script),
        ]
    else:
        command = [freecadcmd(), "-c", f"exec(open({str(script)!r}).read())"]
    done = subprocess.run(
        command,
        capture_output=True,
        text=True,
        env=freecad_env(home),
        timeout=FREECAD_TIMEOUT,
        cwd=work,
        stdin=subprocess.DEVNULL,
    )
    (work / f"{name}.log").write_text(done.stdout + "\n--- stderr\n" + done.stderr)
    assert result.exists(), f"FreeCAD wrote no result (rc {done.returncode}):\n{done.stderr}"
    out = json.loads(result.read_text())
    assert "exception" not in out, out["exception"]
    return out


# --------------------------------------------------------------------------- scenarios

SCENARIO = """
import Mesh, Part, Points
import numpy as np

def box_with_hole(doc):
    box = doc.addObject("Part::Feature", "Box")
    box.Shape = Part.makeBox(40, 30, 20).cut(Part.makeBox(12, 10, 20, App.Vector(14, 10, 0)))
    return box

def chamfered_l():
    shape = Part.makeBox(30, 20, 10).fuse(Part.makeBox(10, 20, 30)).removeSplitter()
    inner = [
        e for e in shape.Edges
        if e.BoundBox.XLength < 1e-9 and e.BoundBox.ZLength < 1e-9
        and abs(e.BoundBox.XMin - 10) < 1e-9 and abs(e.BoundBox.ZMin - 10) < 1e-9
    ]
    return shape.makeChamfer(4, inner).removeSplitter()

def shape_facts(shape):
    return {
        "valid": shape.isValid(),
        "closed": all(s.isClosed() for s in shape.Shells),
        "solids": len(shape.Solids),
        "shells": len(shape.Shells),
        "faces": len(shape.Faces),
        "planar": all(isinstance(f.Surface, Part.Plane) for f in shape.Faces),
        "volume": shape.Volume,
        "edges_shared": all(len(shape.ancestorsOfType(e, Part.Face)) == 2 for e in shape.Edges),
    }

def features(doc):
    return sorted(o.Name for o in doc.Objects)

def main():
    import facetize_workbench
    from facetize_workbench import make_facetized, make_voxel_preview, export_step, Cancelled

    doc = App.newDocument("headless")
    doc.UndoMode = 1
    box = box_with_hole(doc)
    doc.recompute()

    doc.openTransaction("make")
    result = make_facetized(box, resolution=32)
    doc.commitTransaction()
    out["box"] = shape_facts(result.Shape)
    out["box_props"] = {
        "type": result.TypeId,
        "proxy": result.Proxy.Type,
        "source": result.Source.Name,
        "face_count": result.FaceCount,
        "segments": result.Segments,
        "volume_error": result.VolumeError,
        "distance_bound": result.DistanceBound.Value,
        "pitch": result.Pitch.Value,
        "resolution": result.Resolution,
        "size_mode": result.SizeMode,
        "thickness": result.Thickness,
        "grid": result.GridShape,
        "valid": result.Valid,
        "state": list(result.State),
        "face_segments": list(result.FaceSegments),
        "source_visible": box.Visibility,
        "objects": features(doc),
    }
    bad = [m for m in sys.modules if m.split(".")[0] in (
        "cadquery", "OCP", "trimesh", "pyvista", "vtk", "vtkmodules", "build123d")]
    import numpy, facetize
    out["modules"] = {
        "second_kernel": bad,
        "numpy": numpy.__version__,
        "numpy_file": numpy.__file__,
        "facetize_file": facetize.__file__,
        "workbench_file": facetize_workbench.__file__,
        "python": sys.version,
    }

    # a property change and a recompute re-run the pipeline
    doc.openTransaction("resolution")
    result.Resolution = 40
    touched = "Touched" in result.State
    doc.recompute()
    doc.commitTransaction()
    out["resolution_40"] = {
        "touched_before": touched, "grid": result.GridShape, "pitch": result.Pitch.Value,
        "faces": result.FaceCount, "valid": result.Shape.isValid(), "state": list(result.State),
    }
    doc.openTransaction("pitch")
    result.Pitch = 2.0
    mode = result.SizeMode
    doc.recompute()
    doc.commitTransaction()
    out["pitch_2"] = {
        "mode": mode, "grid": result.GridShape, "resolution": result.Resolution,
        "faces": result.FaceCount, "state": list(result.State),
    }
    doc.openTransaction("thickness")
    result.Thickness = "3/2"
    doc.recompute()
    doc.commitTransaction()
    out["thickness"] = {"faces": result.FaceCount, "bound": result.DistanceBound.Value}

    # undo and redo
    doc.undo()
    out["undo_thickness"] = {"thickness": result.Thickness, "bound": result.DistanceBound.Value}
    doc.undo()
    doc.undo()
    out["undo_resolution"] = {"grid": result.GridShape, "faces": result.FaceCount,
                              "valid": result.Shape.isValid()}
    doc.undo()
    out["undo_make"] = {"objects": features(doc), "source_visible": box.Visibility}
    doc.redo()
    again = doc.getObject("Facetized")
    out["redo_make"] = {"objects": features(doc), "faces": again.FaceCount,
                        "shape": shape_facts(again.Shape), "source_visible": box.Visibility}

    # a Mesh object
    mesh = doc.addObject("Mesh::Feature", "Lmesh")
    mesh.Mesh = Mesh.Mesh(chamfered_l().tessellate(0.05))
    doc.recompute()
    from_mesh = make_facetized(mesh, resolution=48)
    out["mesh"] = shape_facts(from_mesh.Shape)
    out["mesh"]["face_count"] = from_mesh.FaceCount
    out["mesh"]["volume_error"] = from_mesh.VolumeError

    # a Points object (a filled cloud)
    cloud = doc.addObject("Points::Feature", "Cloud")
    grid = np.mgrid[0:20:0.5, 0:10:0.5, 0:6:0.5].reshape(3, -1).T + 0.25
    points = Points.Points()
    points.addPoints([App.Vector(*p) for p in grid.tolist()])
    cloud.Points = points
    doc.recompute()
    from_points = make_facetized(cloud, resolution=16)
    out["points"] = shape_facts(from_points.Shape)

    # several sources at once, one result each
    twins = [doc.addObject("Part::Box", f"Twin{i}") for i in range(2)]
    doc.recompute()
    made = make_facetized(twins, resolution=16)
    out["many"] = [[m.Source.Name, m.FaceCount, m.Shape.isValid()] for m in made]

    # voxel preview
    preview = make_voxel_preview(box, resolution=16)
    out["preview"] = {
        "type": preview.TypeId, "label": preview.Label, "facets": preview.Mesh.CountFacets,
        "solid": preview.Mesh.isSolid(), "volume": preview.Mesh.Volume,
    }

    # export
    step = os.path.join(os.getcwd(), "results.step")
    written = export_step([again, from_mesh], step)
    read = Part.read(step)
    out["step"] = {"written": str(written), "solids": len(read.Solids), "valid": read.isValid(),
                   "leftovers": [n for n in os.listdir(os.getcwd()) if n.startswith(".results")]}

    # cancelling leaves the document unchanged
    before = (features(doc), doc.UndoCount, box.Visibility, mesh.Visibility)
    seen = []
    def stop(stage):
        seen.append(stage)
        if stage == "segment":
            raise Cancelled("stop")
    cancelled = error_of(make_facetized, mesh, resolution=32, progress=stop)
    out["cancel"] = {"error": cancelled, "seen": seen,
                     "unchanged": before == (features(doc), doc.UndoCount, box.Visibility,
                                             mesh.Visibility)}

    # without scipy (a FreeCAD that lacks it): the numpy fallbacks agree
    from facetize_workbench import engine
    source = engine.read_source(box)
    settings = engine.Settings.make(resolution=24)
    engine.prepare(source, settings)
    computed = engine.compute(source, settings)
    with_scipy = engine.distance_bound(computed.segmentation, computed.facets)
    filled = engine._fill_enclosed(np.pad(computed.grid.occupancy, 1))
    hollow = np.zeros((7, 7, 7), bool)
    hollow[1:6, 1:6, 1:6] = True
    hollow[2:5, 2:5, 2:5] = False
    saved = {name: sys.modules.get(name) for name in ("scipy.spatial", "scipy.ndimage")}
    sys.modules.update({name: None for name in saved})
    try:
        without = engine.distance_bound(computed.segmentation, computed.facets)
        filled_numpy = engine._fill_enclosed(np.pad(computed.grid.occupancy, 1))
        hollow_filled = engine._fill_enclosed(hollow)
    finally:
        for name, module in saved.items():
            if module is None:
                del sys.modules[name]
            else:
                sys.modules[name] = module
    out["fallbacks"] = {
        "bound": [with_scipy, without],
        "fill_same": bool((filled == filled_numpy).all()),
        "hollow_filled": int(hollow_filled.sum()),
    }

    # save, close, reopen: the proxies come back and recompute
    path = os.path.join(os.getcwd(), "facetized.FCStd")
    doc.saveAs(path)
    App.closeDocument(doc.Name)
    doc = App.openDocument(path)
    reopened = doc.getObject("Facetized")
    reopened.Resolution = 24
    doc.recompute()
    out["reopen"] = {"proxy": type(reopened.Proxy).__name__, "faces": reopened.FaceCount,
                     "grid": reopened.GridShape, "valid": reopened.Shape.isValid(),
                     "state": list(reopened.State)}
"""

BAD_INPUT = """
import Part, Sketcher

def main():
    from facetize_workbench import make_facetized, make_voxel_preview, export_step

    doc = App.newDocument("bad")
    face = doc.addObject("Part::Feature", "Plate")
    face.Shape = Part.makePlane(10, 10)
    shell = doc.addObject("Part::Feature", "OpenShell")
    shell.Shape = Part.Shell(Part.makeBox(5, 5, 5).Faces[:5])
    sketch = doc.addObject("Sketcher::SketchObject", "Sketch")
    sketch.addGeometry(Part.LineSegment(App.Vector(0, 0, 0), App.Vector(5, 0, 0)))
    group = doc.addObject("App::DocumentObjectGroup", "Group")
    box = doc.addObject("Part::Box", "Box")
    doc.recompute()
    before = sorted(o.Name for o in doc.Objects)
    out["errors"] = {
        "empty": error_of(make_facetized, []),
        "none": error_of(make_facetized, None),
        "face": error_of(make_facetized, face),
        "open_shell": error_of(make_facetized, shell),
        "sketch": error_of(make_facetized, sketch),
        "group": error_of(make_facetized, group),
        "bare_shape": error_of(make_facetized, Part.makeBox(1, 1, 1)),
        "mixed": error_of(make_facetized, [box, face]),
        "resolution": error_of(make_facetized, box, resolution=2),
        "both": error_of(make_facetized, box, resolution=32, pitch=1.0),
        "thickness": error_of(make_facetized, box, resolution=32, thickness="1/2"),
        "memory": error_of(make_facetized, box, pitch=1e-3),
        "preview_face": error_of(make_voxel_preview, face),
        "export_nothing": error_of(export_step, [], "x.step"),
        "export_box": error_of(export_step, [box], "x.step"),
    }
    out["unchanged"] = before == sorted(o.Name for o in doc.Objects)
    result = make_facetized(box, resolution=16)
    out["errors"]["export_suffix"] = error_of(export_step, [result], "x.stl")
    result.Thickness = "half"
    doc.recompute()
    out["bad_property"] = {"state": list(result.State), "status": result.getStatusString()}
"""


@pytest.fixture(scope="module")
def freecad_home(tmp_path_factory: pytest.TempPathFactory) -> Path:
    home = tmp_path_factory.mktemp("freecad-home")
    install_workbench(home)
    return home


@pytest.fixture(scope="module")
def scenario(freecad_home: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    return run_script(SCENARIO, freecad_home, tmp_path_factory.mktemp("headless"))


@pytest.fixture(scope="module")
def bad_input(freecad_home: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    return run_script(BAD_INPUT, freecad_home, tmp_path_factory.mktemp("bad"), name="bad")


def assert_solid(facts: dict, faces: int) -> None:
    assert facts["valid"] and facts["closed"] and facts["planar"], facts
    assert facts["edges_shared"], facts
    assert (facts["solids"], facts["shells"], facts["faces"]) == (1, 1, faces), facts


# --------------------------------------------------------------------------- the kernel


def test_freecad_own_python_numpy_and_kernel_only(scenario: dict, freecad_home: Path) -> None:
    modules = scenario["modules"]
    assert modules["second_kernel"] == []
    assert modules["numpy_file"].startswith("/usr/lib/python3/"), modules
    assert int(modules["numpy"].split(".")[0]) == 1, "Debian 12's FreeCAD brings numpy 1.24"
    addon = str(freecad_home / MOD_DIR / "facetize")
    assert modules["facetize_file"].replace("/./", "/").startswith(addon)
    assert modules["workbench_file"].replace("/./", "/").startswith(addon)


# --------------------------------------------------------------------------- results


def test_box_with_hole_gives_a_valid_closed_planar_solid(scenario: dict) -> None:
    assert_solid(scenario["box"], 10)
    props = scenario["box_props"]
    assert props["type"] == "Part::FeaturePython"
    assert props["proxy"] == "Facetize::Facetized"
    assert props["source"] == "Box" and "Box" in props["objects"]
    assert props["source_visible"] is False
    assert props["face_count"] == 10 and props["segments"] == 10
    assert props["resolution"] == 32 and props["size_mode"] == "Resolution"
    assert props["pitch"] == pytest.approx(40 / 32)
    assert props["grid"] == "34 x 26 x 18"
    assert props["thickness"] == "1" and props["valid"] is True
    assert props["state"] == ["Up-to-date"]
    assert props["distance_bound"] == pytest.approx(2 * 40 / 32, rel=1e-6)
    assert 0 <= props["volume_error"] < 0.02
    assert sorted(props["face_segments"]) == list(range(10))


def test_mesh_object(scenario: dict) -> None:
    assert_solid(scenario["mesh"], 9)
    assert scenario["mesh"]["face_count"] == 9
    assert scenario["mesh"]["volume"] == pytest.approx(10160, rel=0.01)
    assert scenario["mesh"]["volume_error"] < 0.01


def test_points_object(scenario: dict) -> None:
    assert_solid(scenario["points"], 6)


def test_one_result_per_source(scenario: dict) -> None:
    assert scenario["many"] == [["Twin0", 6, True], ["Twin1", 6, True]]


def test_recompute_after_a_property_change_reruns(scenario: dict) -> None:
    after = scenario["resolution_40"]
    assert after["touched_before"] is True
    assert after["grid"] == "42 x 32 x 22" and after["pitch"] == pytest.approx(1.0)
    assert after["faces"] == 10 and after["valid"] and after["state"] == ["Up-to-date"]
    pitch = scenario["pitch_2"]
    assert pitch["mode"] == "Pitch"
    assert pitch["grid"] == "22 x 17 x 12" and pitch["resolution"] == 20
    assert pitch["faces"] == 10 and pitch["state"] == ["Up-to-date"]
    assert scenario["thickness"]["bound"] == pytest.approx(2.5 * 2.0)


def test_undo_and_redo(scenario: dict) -> None:
    assert scenario["undo_thickness"] == {"thickness": "1", "bound": pytest.approx(4.0)}
    assert scenario["undo_resolution"] == {"grid": "34 x 26 x 18", "faces": 10, "valid": True}
    assert scenario["undo_make"] == {"objects": ["Box"], "source_visible": True}
    redo = scenario["redo_make"]
    assert redo["objects"] == ["Box", "Facetized"] and redo["faces"] == 10
    assert redo["source_visible"] is False
    assert_solid(redo["shape"], 10)


def test_voxel_preview_is_a_closed_mesh(scenario: dict) -> None:
    preview = scenario["preview"]
    assert preview["type"] == "Mesh::Feature" and preview["label"] == "Box voxels"
    assert preview["solid"] is True and preview["facets"] > 0
    assert preview["volume"] == pytest.approx(21600, rel=0.15)


def test_export_simplified_step(scenario: dict) -> None:
    step = scenario["step"]
    assert step["solids"] == 2 and step["valid"] and step["leftovers"] == []


def test_cancel_leaves_the_document_unchanged(scenario: dict) -> None:
    cancel = scenario["cancel"]
    assert cancel["error"][0] == "Cancelled"
    assert cancel["seen"][-1] == "segment" and cancel["unchanged"] is True


def test_numpy_fallbacks_without_scipy(scenario: dict) -> None:
    fallbacks = scenario["fallbacks"]
    with_scipy, without = fallbacks["bound"]
    assert without == pytest.approx(with_scipy)
    assert fallbacks["fill_same"] is True
    assert fallbacks["hollow_filled"] == 125


def test_saved_document_reopens_and_recomputes(scenario: dict) -> None:
    reopen = scenario["reopen"]
    assert reopen["proxy"] == "Facetized"
    assert reopen["grid"] == "26 x 20 x 14"
    assert reopen["valid"] and reopen["state"] == ["Up-to-date"]


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("case", "kind", "fragments"),
    [
        ("empty", "InputError", ["nothing to facetize", "empty"]),
        ("none", "InputError", ["nothing to facetize"]),
        ("face", "InputError", ["Plate (Part::Feature)", "face with no solid"]),
        ("open_shell", "InputError", ["OpenShell (Part::Feature)", "shell with no solid"]),
        ("sketch", "InputError", ["Sketch (Sketcher::SketchObject)", "no solid"]),
        ("group", "InputError", ["Group (App::DocumentObjectGroup)", "not a Part solid"]),
        ("bare_shape", "InputError", ["not a document object"]),
        ("mixed", "InputError", ["Plate (Part::Feature)"]),
        ("resolution", "InputError", ["resolution must be an integer >= 4"]),
        ("both", "InputError", ["either resolution or pitch"]),
        ("thickness", "InputError", ["thickness must be at least 1"]),
        ("memory", "ResourceError", ["Box (Part::Box)", "use a pitch of at least"]),
        ("preview_face", "InputError", ["Plate (Part::Feature)"]),
        ("export_nothing", "InputError", ["nothing to export"]),
        ("export_box", "InputError", ["Box (Part::Box)", "not a facetize result"]),
        ("export_suffix", "InputError", ["x.stl", "unknown output extension"]),
    ],
)
def test_bad_input_gives_a_clear_error(
    bad_input: dict, case: str, kind: str, fragments: list[str]
) -> None:
    error = bad_input["errors"][case]
    assert error is not None, f"{case}: no error"
    assert error[0] == kind, error
    for fragment in fragments:
        assert fragment in error[1], error


def test_bad_input_changes_nothing(bad_input: dict) -> None:
    assert bad_input["unchanged"] is True


def test_bad_property_marks_the_feature_with_the_reason(bad_input: dict) -> None:
    bad = bad_input["bad_property"]
    assert "Invalid" in bad["state"] or "Error" in bad["state"], bad
    assert "thickness" in bad["status"], bad


# --------------------------------------------------------------------------- install


def test_install_and_uninstall(tmp_path: Path) -> None:
    home = tmp_path / "home"
    home.mkdir()
    done = facetize_cli("freecad", "install", home=home)
    assert done.returncode == 0, done.stdout + done.stderr
    target = home / MOD_DIR / "facetize"
    assert f"linked the facetize workbench into {target}" in done.stdout
    assert "FreeCAD loads it: FreeCAD 0.20" in done.stdout
    assert "numpy 1." in done.stdout and "/usr/lib/python3/" in done.stdout
    assert (target / "facetize").is_symlink() and (target / "InitGui.py").is_symlink()
    assert (target / ".facetize-install.json").is_file()

    # the folder is the one FreeCAD 0.20 reads, and FreeCAD imports from it
    probe = run_script(
        """
        def main():
            import facetize, facetize_workbench
            out["user_dir"] = App.getUserAppDataDir()
            out["facetize"] = facetize.__file__
        """,
        home,
        tmp_path / "probe",
    )
    assert Path(probe["user_dir"]) / "Mod" == target.parent
    assert str(target) in probe["facetize"].replace("/./", "/")

    # reinstall as a copy: no links left
    done = facetize_cli("freecad", "install", "--copy", "--no-check", home=home)
    assert done.returncode == 0, done.stderr
    assert not any(path.is_symlink() for path in target.rglob("*"))
    assert (target / "facetize" / "__init__.py").is_file()
    assert any((target / "facetize").glob("_core*.so"))

    done = facetize_cli("freecad", "uninstall", home=home)
    assert done.returncode == 0 and f"removed {target}" in done.stdout
    assert not target.exists()
    assert (REPO / "workbench" / "InitGui.py").exists()  # the links' targets are kept
    done = facetize_cli("freecad", "uninstall", home=home)
    assert done.returncode == 0 and "nothing to remove" in done.stdout


def test_install_leaves_a_foreign_folder_alone(tmp_path: Path) -> None:
    foreign = tmp_path / "mods" / "facetize"
    foreign.mkdir(parents=True)
    (foreign / "mine.txt").write_text("keep")
    for command in (["install", "--no-check"], ["uninstall"]):
        done = facetize_cli("freecad", *command, "--mod-dir", str(foreign.parent), home=tmp_path)
        assert done.returncode == 2, done.stdout
        assert "was not made by 'facetize freecad install'" in done.stderr
        assert done.stderr.startswith("facetize: error: ")
    assert (foreign / "mine.txt").read_text() == "keep"


# --------------------------------------------------------------------------- backends

BODIES = """
import Part

def facts(shape):
    return {
        "valid": shape.isValid(),
        "solids": len(shape.Solids),
        "shells": len(shape.Shells),
        "faces": len(shape.Faces),
        "volume": shape.Volume,
    }

def main():
    from facetize_workbench import make_facetized

    doc = App.newDocument("bodies")
    hollow = doc.addObject("Part::Feature", "Hollow")
    hollow.Shape = Part.makeBox(30, 30, 30).cut(Part.makeBox(10, 10, 10, App.Vector(10, 10, 10)))
    two = doc.addObject("Part::Feature", "Two")
    two.Shape = Part.makeCompound(
        [Part.makeBox(40, 30, 20), Part.makeBox(12, 12, 16, App.Vector(60, 0, 0))]
    )
    doc.recompute()
    out["hollow"] = facts(make_facetized(hollow, resolution=32).Shape)
    out["two"] = facts(make_facetized(two, resolution=48).Shape)
"""


def test_cavities_and_bodies_match_the_ocp_backend(
    freecad_home: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    # The same parts through the OCP backend in this process: FreeCAD's Part must give
    # the same solids (one per body, cavities as inner shells), faces and volumes.
    import cadquery as cq

    from facetize import simplify
    from facetize.backends import ocp

    out = run_script(BODIES, freecad_home, tmp_path_factory.mktemp("bodies"), name="bodies")
    hollow = (
        cq.Workplane()
        .box(30, 30, 30, centered=False)
        .cut(cq.Workplane().box(10, 10, 10, centered=False).translate((10, 10, 10)))
    )
    two = cq.Workplane().add(
        cq.Compound.makeCompound(
            [cq.Solid.makeBox(40, 30, 20), cq.Solid.makeBox(12, 12, 16, cq.Vector(60, 0, 0))]
        )
    )
    for name, part, resolution, solids, shells in [
        ("hollow", hollow, 32, 1, 2),
        ("two", two, 48, 2, 2),
    ]:
        got = out[name]
        report = ocp.shape_report(simplify(part, resolution=resolution, progress=False).shape)
        assert got["valid"] and (got["solids"], got["shells"]) == (solids, shells), got
        assert got["faces"] == report["faces"] == 6 * shells
        assert got["volume"] == pytest.approx(report["volume"], rel=1e-9)


WALLS = """
import numpy as np

def main():
    import facetize
    from facetize import VoxelGrid, facet
    from facetize.brep import to_shape

    # A block with a ring-shaped cavity (8 voxels around a set one), sealed by a build
    # without the repairs, then given its voxel wall.
    occupancy = np.zeros((20, 18, 16), bool)
    occupancy[2:18, 2:16, 2:14] = True
    for i in range(6, 9):
        for j in range(5, 8):
            if (i, j) != (7, 6):
                occupancy[i, j, 4] = False
    grid = VoxelGrid(np.zeros(3), 1.0, occupancy)
    segmentation = facetize.segment_planes(facetize.surfels(grid))
    sealed = facet.build_facets(segmentation, spike_repair=False)
    standing = facet._Standing.of(sealed, segmentation)
    walled = facet._with_cavity_walls(segmentation, sealed, standing)
    shape = to_shape(walled, backend="freecad")
    out["walls"] = {
        "valid": shape.isValid(),
        "solids": len(shape.Solids),
        "shells": len(shape.Shells),
        "faces": len(shape.Faces),
        "model_faces": len(walled),
        "volume": shape.Volume,
        "voxels": int(occupancy.sum()),
    }
"""


def test_a_cavity_wall_is_an_inner_shell_in_freecad_too(
    freecad_home: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    # FreeCAD's Part builds the voxel wall of a lost cavity as the solid's inner shell,
    # with the model's faces and the voxels' volume exactly.
    out = run_script(WALLS, freecad_home, tmp_path_factory.mktemp("walls"), name="walls")
    got = out["walls"]
    assert got["valid"] and (got["solids"], got["shells"]) == (1, 2), got
    assert got["faces"] == got["model_faces"]
    assert got["volume"] == pytest.approx(got["voxels"], rel=1e-9)


# --------------------------------------------------------------------------- EGI

EGI_SCENARIO = """
import os

def main():
    from facetize_workbench import make_polyhedron_from_egi

    doc = App.newDocument("egi")
    table = os.path.join(os.getcwd(), "box.csv")
    with open(table, "w") as handle:
        handle.write("nx,ny,nz,area\\n")
        for row in ["1,0,0,12", "-1,0,0,12", "0,1,0,8", "0,-1,0,8", "0,0,1,6", "0,0,-1,6"]:
            handle.write(row + "\\n")
    box = make_polyhedron_from_egi(table, doc=doc)
    shape = box.Shape
    out["box"] = {
        "valid": shape.isValid(),
        "faces": len(shape.Faces),
        "volume": shape.Volume,
        "lengths": sorted(
            [shape.BoundBox.XLength, shape.BoundBox.YLength, shape.BoundBox.ZLength]
        ),
        "face_count": box.FaceCount,
        "vanished": box.VanishedFaces,
        "label": box.Label,
    }
    octahedron = [(sx, sy, sz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    made = make_polyhedron_from_egi((octahedron, [1.0] * 8), doc=doc)
    out["octahedron"] = {"faces": len(made.Shape.Faces), "vertices": len(made.Shape.Vertexes)}
    before = len(doc.Objects)
    bad = os.path.join(os.getcwd(), "bad.csv")
    with open(bad, "w") as handle:
        handle.write("nx,ny,nz,area\\n1,0,0,1\\n0,1,0,1\\n")
    out["bad"] = error_of(make_polyhedron_from_egi, bad, doc=doc)
    out["half_space"] = error_of(
        make_polyhedron_from_egi, ([(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 1)], [1] * 4), doc=doc
    )
    out["unchanged"] = len(doc.Objects) == before
"""


def test_polyhedron_from_egi(freecad_home: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    out = run_script(EGI_SCENARIO, freecad_home, tmp_path_factory.mktemp("egi"), name="egi")
    box = out["box"]
    assert box["valid"] and box["faces"] == box["face_count"] == 6 and box["vanished"] == "none"
    assert box["volume"] == pytest.approx(24.0, rel=1e-9)
    assert box["lengths"] == pytest.approx([2.0, 3.0, 4.0], rel=1e-9)
    assert box["label"] == "box polyhedron"
    assert out["octahedron"] == {"faces": 8, "vertices": 6}
    assert out["bad"][0] == "InputError" and "bad.csv" in out["bad"][1]
    assert out["half_space"][0] == "InputError" and "half-space" in out["half_space"][1]
    assert out["unchanged"]
