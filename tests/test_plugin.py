"""cadquery and build123d integration: chaining, builders, compounds, assemblies, errors."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import build123d as bd
import cadquery as cq
import pytest
from parts import l_prism

import facetize.cadquery as fcq
from facetize import FacetizeError, InputError, simplify
from facetize.build123d import facetize as facetize_bd
from facetize.cli import main as cli_main

#: Resolution of most tests: 40, 30, 20, 16, 10, 8 and 4 are whole numbers of voxels of
#: their solids at it, so axis-aligned boxes come out with their exact volume.
RES = 32


def planar(shape: cq.Shape) -> bool:
    return all(face.geomType() == "PLANE" for face in shape.Faces())


def same_location(a: cq.Location, b: cq.Location) -> bool:
    (ta, ra), (tb, rb) = a.toTuple(), b.toTuple()
    return all(math.isclose(x, y, abs_tol=1e-9) for x, y in zip(ta + ra, tb + rb))


def placement(location: bd.Location) -> tuple[float, ...]:
    return (*location.position, *location.orientation)


def alone(shape: cq.Shape) -> tuple[int, float]:
    """Faces and volume of the proxy of `shape` simplified by itself, in its own frame."""
    local = shape.located(cq.Location())
    result = simplify(local, resolution=RES, progress=False)
    solid = cq.Shape.cast(result.shape)
    return len(solid.Faces()), solid.Volume()


# --------------------------------------------------------------------------- cadquery


def test_importing_the_cadquery_plugin_adds_exactly_one_method() -> None:
    code = (
        "import cadquery as cq; names = lambda: {c: set(dir(c)) for c in "
        "(cq.Workplane, cq.Shape, cq.Solid, cq.Compound, cq.Assembly)}; before = names();"
        "import facetize.cadquery; after = names();"
        "print(sorted(f'{c.__name__}.{n}' for c in after for n in after[c] - before[c]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "['Workplane.facetize']"


def test_workplane_facetize_chains() -> None:
    base = cq.Workplane().box(40, 30, 20)
    proxy = base.facetize(resolution=RES)
    assert isinstance(proxy, cq.Workplane)
    assert proxy.parent is base
    solid = proxy.val()
    assert isinstance(solid, cq.Solid) and solid.isValid()
    assert len(solid.Faces()) == 6
    assert solid.Volume() == pytest.approx(24000, rel=1e-9)
    # The chain goes on: the proxy is a normal cadquery solid.
    drilled = proxy.faces(">Z").workplane().hole(5).val()
    assert drilled.isValid() and len(drilled.Faces()) == 7
    assert drilled.Volume() == pytest.approx(24000 - math.pi * 2.5**2 * 20, rel=1e-6)


def test_workplane_facetize_acts_on_the_solid_of_the_chain() -> None:
    cylinder = cq.Workplane().cylinder(20, 10)
    # Faces selected, or a workplane on a face: the chain's solid is simplified, as
    # cadquery's own operations (hole, shell...) find it.
    for chain in (cylinder.faces(">Z"), cylinder.faces(">Z").workplane()):
        proxy = chain.facetize(resolution=RES)
        assert proxy.parent is chain
        (solid,) = proxy.vals()
        assert isinstance(solid, cq.Solid) and solid.isValid() and planar(solid)
        assert len(solid.Faces()) > 6
        assert solid.Volume() == pytest.approx(math.pi * 100 * 20, rel=0.05)
    # The input is not changed.
    assert {face.geomType() for face in cylinder.val().Faces()} == {"PLANE", "CYLINDER"}


def test_workplane_with_several_solids_gives_a_compound_of_proxies() -> None:
    small = cq.Solid.makeBox(4, 8, 16).moved(cq.Location(cq.Vector(100, 0, 0)))
    chain = cq.Workplane().box(40, 30, 20).add(small)
    (proxy,) = chain.facetize(resolution=RES).vals()
    assert isinstance(proxy, cq.Compound)
    solids = proxy.Solids()
    assert [len(s.Faces()) for s in solids] == [6, 6]
    # Each solid at its own resolution: the small box is 32 voxels high, not 3.
    assert [s.Volume() for s in solids] == pytest.approx([24000, 512], rel=1e-9)
    assert same_location(solids[1].location(), small.location())


def test_function_returns_the_kind_it_is_given() -> None:
    solid = cq.Solid.makeBox(16, 8, 4)
    assert isinstance(fcq.facetize(solid, resolution=RES), cq.Solid)
    compound = cq.Compound.makeCompound([solid, solid.moved(cq.Location(cq.Vector(0, 0, 10)))])
    assert isinstance(fcq.facetize(compound, resolution=RES), cq.Compound)
    chain = cq.Workplane().box(16, 8, 4)
    proxy = fcq.facetize(chain, resolution=RES)
    assert isinstance(proxy, cq.Workplane) and proxy.parent is chain
    assembly = cq.Assembly(chain, name="only")
    assert isinstance(fcq.facetize(assembly, resolution=RES), cq.Assembly)


def test_compound_solids_are_simplified_each_on_its_own_frame_and_location() -> None:
    big = cq.Solid.makeBox(40, 30, 20)
    small = cq.Solid.makeBox(4, 8, 16).moved(cq.Location(cq.Vector(60, 0, 0)))
    ell = l_prism().val()
    placed = cq.Location(cq.Vector(0, 80, 5), cq.Vector(1, 1, 1), 37)
    ell_placed = ell.moved(placed)
    inner = cq.Compound.makeCompound([small, ell_placed])
    compound = cq.Compound.makeCompound([big, inner])
    proxy = fcq.facetize(compound, resolution=RES)

    # The structure is kept: a compound of a solid and a compound of two solids.
    members = list(proxy)
    assert isinstance(members[0], cq.Solid) and isinstance(members[1], cq.Compound)
    solids = proxy.Solids()
    assert len(solids) == 3 and all(s.isValid() and planar(s) for s in solids)
    # Face counts per solid, and each solid's proxy is the one it gets alone.
    assert [len(s.Faces()) for s in solids] == [6, 6, 8]
    for solid, source in zip(solids, (big, small, ell)):
        faces, volume = alone(source)
        assert len(solid.Faces()) == faces
        assert solid.Volume() == pytest.approx(volume, rel=1e-9)
    assert solids[1].Volume() == pytest.approx(512, rel=1e-9)
    # Locations are kept, and the proxies sit where their solids are.
    for solid, source in zip(solids, (big, small, ell_placed)):
        assert same_location(solid.location(), source.location())
        assert (solid.Center() - source.Center()).Length < 1.0


def rgba(color: cq.Color) -> tuple[float, ...]:
    return tuple(round(c, 6) for c in color.toTuple())


def colour(node: cq.Assembly) -> tuple[float, ...] | None:
    return None if node.color is None else rgba(node.color)


def sample_assembly() -> cq.Assembly:
    top = cq.Assembly(name="top")
    top.add(
        cq.Workplane().box(16, 8, 4),
        name="plate",
        color=cq.Color(1, 0, 0, 1),
        loc=cq.Location(cq.Vector(30, 0, 0), cq.Vector(0, 0, 1), 30),
        metadata={"part": "P-1"},
    )
    arm = cq.Assembly(name="arm", loc=cq.Location(cq.Vector(0, 0, 40)))
    arm.add(cq.Workplane().cylinder(10, 5), name="pin", color=cq.Color(0, 0, 1, 1))
    two = cq.Workplane().box(8, 8, 8).add(cq.Solid.makeBox(4, 4, 4).moved(cq.Location((20, 0, 0))))
    arm.add(two, name="pair", color=cq.Color(0, 1, 0, 1), loc=cq.Location(cq.Vector(0, 20, 0)))
    top.add(arm)
    return top


def test_assembly_keeps_names_colours_locations_and_metadata() -> None:
    source = sample_assembly()
    proxy = fcq.facetize_assembly(source, resolution=RES)
    assert [name for name, _ in proxy.traverse()] == [name for name, _ in source.traverse()]
    for (name, node), (_, original) in zip(proxy.traverse(), source.traverse()):
        assert colour(node) == colour(original), name
        assert same_location(node.loc, original.loc), name
        assert node.metadata == original.metadata, name
    objects = dict(proxy.traverse())
    assert objects["top"].obj is None and objects["arm"].obj is None
    plate, pin, pair = (objects[n].obj for n in ("plate", "pin", "pair"))
    assert isinstance(plate, cq.Solid) and len(plate.Faces()) == 6
    assert plate.Volume() == pytest.approx(512, rel=1e-9)
    assert isinstance(pin, cq.Solid) and planar(pin) and len(pin.Faces()) > 6
    assert isinstance(pair, cq.Compound) and [len(s.Faces()) for s in pair.Solids()] == [6, 6]
    assert [s.Volume() for s in pair.Solids()] == pytest.approx([512, 64], rel=1e-9)
    # The source is not changed.
    assert isinstance(dict(source.traverse())["pin"].obj, cq.Workplane)


def test_assembly_exports_to_one_step_file_with_names_and_colours(tmp_path: Path) -> None:
    source = sample_assembly()
    path = tmp_path / "proxy.step"
    fcq.facetize(source, resolution=RES).export(str(path))
    back = cq.Assembly.importStep(str(path))
    nodes, back_nodes = dict(source.traverse()), dict(back.traverse())
    leaves = {name: node for name, node in back_nodes.items() if node.obj is not None}
    assert set(leaves) == {"plate", "pin", "pair"}
    for name, node in leaves.items():
        original = nodes[name]
        # A compound's colour comes back on each of its solids (cadquery's subshapes).
        found = {colour(node)} if node.color else set(map(rgba, node._subshape_colors.values()))
        assert found == {colour(original)}, name
        assert same_location(node.loc, original.loc), name
        solids = node.obj.Solids()
        assert solids and all(s.isValid() and planar(s) for s in solids), name
    assert same_location(back_nodes["arm"].loc, nodes["arm"].loc)
    assert len(leaves["plate"].obj.Faces()) == 6
    assert [s.Volume() for s in leaves["pair"].obj.Solids()] == pytest.approx([512, 64])
    # The world placement of every solid is the source's.
    world = cq.Compound.makeCompound(list(back.toCompound().Solids()))
    original = cq.Compound.makeCompound(list(source.toCompound().Solids()))
    assert (world.Center() - original.Center()).Length < 0.5


def test_assembly_node_without_a_solid_keeps_its_place_without_an_object() -> None:
    assembly = cq.Assembly(name="top")
    assembly.add(cq.Workplane().box(16, 8, 4), name="plate")
    assembly.add(cq.Workplane().rect(3, 3), name="outline", color=cq.Color(1, 1, 0, 1))
    proxy = fcq.facetize_assembly(assembly, resolution=RES)
    outline = dict(proxy.traverse())["outline"]
    assert outline.obj is None
    assert colour(outline) == colour(dict(assembly.traverse())["outline"])


# --------------------------------------------------------------------------- build123d


def test_build123d_facetize_returns_a_solid_with_label_colour_location() -> None:
    box = bd.Box(16, 8, 4)
    box.label, box.color = "plate", bd.Color("red")
    box.location = bd.Location((5, 0, 0), (0, 0, 30))
    solid = facetize_bd(box, resolution=RES)
    assert isinstance(solid, bd.Solid) and solid.is_valid
    assert len(solid.faces()) == 6
    assert solid.volume == pytest.approx(512, rel=1e-9)
    assert solid.label == "plate" and tuple(solid.color) == tuple(box.color)
    assert (solid.center() - box.center()).length < 1e-6
    assert placement(solid.location) == pytest.approx(placement(box.solids()[0].location))


def test_build123d_compound_gives_one_proxy_per_solid() -> None:
    part = bd.Box(40, 30, 20) + bd.Pos(60, 0, 0) * bd.Box(4, 8, 16)
    assert len(part.solids()) == 2
    proxy = facetize_bd(part, resolution=RES)
    assert isinstance(proxy, bd.Compound)
    assert [len(s.faces()) for s in proxy.solids()] == [6, 6]
    assert [s.volume for s in proxy.solids()] == pytest.approx([24000, 512], rel=1e-9)
    several = facetize_bd(
        [bd.Box(16, 8, 4), bd.Pos(0, 0, 20) * bd.Cylinder(5, 10)], resolution=RES
    )
    assert isinstance(several, bd.Compound) and len(several.children) == 2
    assert isinstance(several.children[0], bd.Solid) and len(several.children[0].faces()) == 6


def test_build123d_assembly_keeps_its_tree() -> None:
    plate = bd.Solid.make_box(16, 8, 4)
    plate.label, plate.color = "plate", bd.Color("blue")
    pin = bd.Solid.make_cylinder(5, 10)
    pin.label, pin.location = "pin", bd.Location((10, 0, 0), (90, 0, 0))
    arm = bd.Compound(children=[pin], label="arm")
    arm.location = bd.Location((0, 0, 25))
    top = bd.Compound(children=[plate, arm], label="top", color=bd.Color("green"))
    proxy = facetize_bd(top, resolution=RES)
    assert isinstance(proxy, bd.Compound) and proxy.label == "top"
    assert tuple(proxy.color) == tuple(top.color)
    assert [c.label for c in proxy.children] == ["plate", "arm"]
    new_plate, new_arm = proxy.children
    assert tuple(new_plate.color) == tuple(plate.color)
    assert new_plate.volume == pytest.approx(512, rel=1e-9)
    assert placement(new_arm.location) == pytest.approx(placement(arm.location))
    (new_pin,) = new_arm.children
    assert new_pin.label == "pin" and placement(new_pin.location) == pytest.approx(
        placement(pin.location)
    )
    assert placement(new_pin.global_location) == pytest.approx(placement(pin.global_location))
    assert all(f.geom_type == bd.GeomType.PLANE for f in new_pin.faces())
    assert (new_pin.center() - pin.center()).length < 0.5


def test_build123d_builder_part_is_replaced_by_default() -> None:
    with bd.BuildPart() as part:
        bd.Box(40, 30, 20)
        bd.Cylinder(8, 20, mode=bd.Mode.SUBTRACT)
        drilled = part.part
        result = facetize_bd(resolution=RES)
    assert isinstance(result, bd.Solid)
    faces = part.part.faces()
    assert len(faces) == len(result.faces()) > 6
    assert all(f.geom_type == bd.GeomType.PLANE for f in faces)
    assert part.part.volume == pytest.approx(result.volume, rel=1e-9)
    assert result.volume == pytest.approx(drilled.volume, rel=0.02)


# The tool is 10 x 10 x 40 at x = 20: it overlaps the 40 x 30 x 20 box by 5 x 10 x 20.
@pytest.mark.parametrize(
    ("mode", "volume"),
    [
        (bd.Mode.ADD, 24000 + 4000 - 1000),
        (bd.Mode.SUBTRACT, 24000 - 1000),
        (bd.Mode.INTERSECT, 1000),
        (bd.Mode.REPLACE, 4000),
        (bd.Mode.PRIVATE, 24000),
    ],
)
def test_build123d_builder_modes(mode: bd.Mode, volume: float) -> None:
    tool = bd.Pos(20, 0, 0) * bd.Box(10, 10, 40)
    with bd.BuildPart() as part:
        bd.Box(40, 30, 20)
        result = facetize_bd(tool, resolution=RES, mode=mode)
    assert isinstance(result, bd.Solid) and result.volume == pytest.approx(4000, rel=1e-9)
    assert part.part.volume == pytest.approx(volume, rel=1e-9)
    assert part.part.is_valid


# --------------------------------------------------------------------------- errors


@pytest.fixture(scope="module")
def box_step(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("plugin") / "box.step"
    cq.exporters.export(cq.Workplane().box(40, 30, 20), str(path))
    return path


def cli_error(capsys: pytest.CaptureFixture[str], path: Path, *options: str) -> str:
    """Return what the CLI says is wrong: its error line after ``<input>: ``."""
    status = cli_main(["simplify", str(path), "-o", str(path.with_name("x.step")), "-q", *options])
    assert status == 2
    line = capsys.readouterr().err.strip()
    prefix = f"facetize: error: {path}: "
    assert line.startswith(prefix), line
    return line[len(prefix) :]


@pytest.mark.parametrize(
    ("options", "cli"),
    [
        ({"resolution": 3}, ["--resolution", "3"]),
        ({"pitch": 0.0}, ["--pitch", "0"]),
        ({"pitch": -2.5}, ["--pitch", "-2.5"]),
        ({"thickness": "1/2"}, ["--thickness", "1/2"]),
        ({"thickness": "thick"}, ["--thickness", "thick"]),
    ],
)
def test_bad_options_raise_the_cli_messages(
    options: dict, cli: list[str], box_step: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    expected = cli_error(capsys, box_step, *cli)
    cases = [
        ("cadquery Workplane", lambda: cq.Workplane().box(40, 30, 20).facetize(**options)),
        ("cadquery Solid", lambda: fcq.facetize(cq.Solid.makeBox(4, 3, 2), **options)),
        ("cadquery Assembly 'a'", lambda: fcq.facetize(cq.Assembly(name="a"), **options)),
        ("build123d Box", lambda: facetize_bd(bd.Box(4, 3, 2), **options)),
    ]
    for label, call in cases:
        with pytest.raises(InputError) as caught:
            call()
        assert str(caught.value) == f"{label}: {expected}"


def test_pitch_and_resolution_together_are_refused() -> None:
    with pytest.raises(InputError, match="^cadquery Workplane: give either pitch or resolution"):
        cq.Workplane().box(4, 3, 2).facetize(pitch=1.0, resolution=16)


def test_a_solid_that_fails_is_named_with_the_cli_message(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tiny = cq.Solid.makeBox(0.01, 0.01, 0.01).moved(cq.Location(cq.Vector(50, 0, 0)))
    path = tmp_path / "tiny.step"
    cq.exporters.export(tiny, str(path))
    expected = cli_error(capsys, path, "--pitch", "1")
    compound = cq.Compound.makeCompound([cq.Solid.makeBox(40, 30, 20), tiny])
    with pytest.raises(InputError) as caught:
        fcq.facetize(compound, pitch=1.0)
    assert str(caught.value) == f"cadquery Compound (solid 2 of 2): {expected}"
    assembly = cq.Assembly(name="top").add(tiny, name="speck")
    with pytest.raises(InputError) as caught:
        fcq.facetize_assembly(assembly, pitch=1.0)
    assert str(caught.value) == f"cadquery Assembly 'top/speck': {expected}"


NO_SOLID = "holds no solid to facetize"


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: cq.Workplane(), f"cadquery Workplane: {NO_SOLID} (it is empty)"),
        (lambda: cq.Workplane().rect(3, 3), f"cadquery Workplane: {NO_SOLID}, only 4 edges"),
        (lambda: cq.Workplane().rect(3, 3).val(), f"cadquery Wire: {NO_SOLID}, only 4 edges"),
        (
            lambda: cq.Workplane().box(3, 3, 3).faces(">Z").val(),
            f"cadquery Face: {NO_SOLID}, only 1 face",
        ),
        (
            lambda: cq.Assembly(cq.Workplane().rect(3, 3), name="flat"),
            f"cadquery Assembly 'flat': {NO_SOLID}, only 4 edges",
        ),
        (
            lambda: 42,
            "builtins int: unsupported type; expected a cadquery Workplane, Shape or Assembly",
        ),
    ],
)
def test_cadquery_inputs_without_a_solid(make, message: str) -> None:
    with pytest.raises(InputError) as caught:
        fcq.facetize(make(), resolution=RES)
    assert str(caught.value) == message
    assert isinstance(caught.value, FacetizeError) and isinstance(caught.value, ValueError)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: bd.Face.make_rect(2, 2), f"build123d Face: {NO_SOLID}, only 1 face"),
        (lambda: bd.Compound([]), f"build123d Compound: {NO_SOLID} (it is empty)"),
        (lambda: [bd.Face.make_rect(2, 2)] * 2, f"2 build123d objects: {NO_SOLID}, only 2 faces"),
        (lambda: [], "facetize: no shape given (objects is empty)"),
        (
            lambda: "box",
            "builtins str: unsupported type; expected a build123d Shape (Solid, Part, Compound)",
        ),
    ],
)
def test_build123d_inputs_without_a_solid(make, message: str) -> None:
    with pytest.raises(InputError) as caught:
        facetize_bd(make(), resolution=RES)
    assert str(caught.value) == message


def test_build123d_needs_a_shape_or_a_part_in_a_buildpart() -> None:
    with pytest.raises(InputError, match="no shape given, and no BuildPart with a part"):
        facetize_bd(resolution=RES)
    with bd.BuildPart():
        with pytest.raises(InputError, match="no shape given, and no BuildPart with a part"):
            facetize_bd(resolution=RES)


def test_build123d_refuses_sketch_and_line_builders() -> None:
    box = bd.Box(4, 4, 4)
    with bd.BuildSketch() as sketch:
        bd.Rectangle(4, 4)
        with pytest.raises(InputError, match="not in a BuildSketch"):
            facetize_bd(box, resolution=RES)
    assert sketch.sketch.area == pytest.approx(16)
    with bd.BuildLine():
        with pytest.raises(InputError, match="not in a BuildLine"):
            facetize_bd(box, resolution=RES)
