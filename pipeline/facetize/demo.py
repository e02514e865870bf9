"""The demo part: a planar L-bracket with a blind pocket and a chamfer, tilted off-axis.

cadquery is imported only when the part is built, so importing this module loads no
CAD kernel.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import cadquery

log = logging.getLogger(__name__)

Vector3 = tuple[float, float, float]

#: Base plate length (x), width (y) and thickness (z), in mm.
BASE = (60.0, 40.0, 8.0)
#: Wall thickness (x) and total height (z) at the x = 0 end, in mm.
WALL = (8.0, 40.0)
#: Blind pocket length (x), width (y) and depth (z), and its lowest x, y corner, in mm.
POCKET = (30.0, 20.0, 4.0)
POCKET_CORNER = (22.0, 10.0)
#: Leg of the 45-degree chamfer on the wall's top outer edge, in mm.
CHAMFER = 4.0
#: Rotations applied in order, as (axis, degrees) about the origin.
ROTATIONS = (((0.0, 0.0, 1.0), 25.0), ((1.0, 0.0, 0.0), 15.0), ((0.0, 1.0, 0.0), 10.0))


def _box(size: Vector3, corner: Vector3) -> cadquery.Workplane:
    """Return an axis-aligned box with its lowest corner at `corner`."""
    import cadquery as cq

    return cq.Workplane("XY").box(*size, centered=False).translate(corner)


def _upright() -> cadquery.Workplane:
    """Return the bracket before rotation: base along +x, wall at x = 0, pocket, chamfer."""
    length, width, thickness = BASE
    wall_thickness, height = WALL
    bracket = _box(BASE, (0.0, 0.0, 0.0)).union(_box((wall_thickness, width, height), (0, 0, 0)))
    pocket_corner = (*POCKET_CORNER, thickness - POCKET[2])
    bracket = bracket.cut(_box(POCKET, pocket_corner))
    return bracket.edges("|Y").edges(">Z").edges("<X").chamfer(CHAMFER)


def demo_part() -> cadquery.Workplane:
    """Build the demo bracket: every face planar, none axis-aligned.

    An L-bracket (base 60 x 40 x 8 mm, wall 8 mm thick and 40 mm high at one end) with a
    30 x 20 x 4 mm blind pocket in the base and a 4 mm 45-degree chamfer on the wall's top
    outer edge, rotated 25 degrees about z, then 15 about x, then 10 about y.

    Returns
    -------
    cadquery.Workplane
        A Workplane holding the one solid.
    """
    part = _upright()
    for axis, degrees in ROTATIONS:
        part = part.rotate((0.0, 0.0, 0.0), axis, degrees)
    return part


def demo_face_count() -> int:
    """Return the number of planar faces of `demo_part` (all its faces), counted with OCP.

    Returns
    -------
    int
        Planar face count; a warning is logged if any face is not planar.
    """
    from .backends import ocp

    normals, curved = ocp.plane_normals(demo_part())
    if curved:
        log.warning("the demo part has %d non-planar faces", curved)
    return len(normals)


#: Files `run_demo` writes, in the order of its summary.
DEMO_FILES = ("demo-input.step", "demo-facets.step", "demo-report.json", "demo.png")


def run_demo(directory: Path, *, resolution: int | None = None, progress: bool = True) -> dict:
    """Simplify the demo bracket and write its input, result, report and picture.

    Parameters
    ----------
    directory : Path
        Where to write `DEMO_FILES` (created if missing).
    resolution : int, optional
        Voxels along the largest extent (default 128).
    progress : bool, default True
        Show a progress bar on stderr.

    Returns
    -------
    dict
        The run's report.
    """
    from .backends import ocp
    from .export import write_result
    from .simplify import simplify

    directory.mkdir(parents=True, exist_ok=True)
    part = demo_part()
    result = simplify(part, resolution=resolution, progress=progress)
    result.report["input"] = "demo bracket (facetize demo)"
    paths = [directory / name for name in DEMO_FILES]
    write_result(
        result,
        paths[1],
        report_path=paths[2],
        picture_path=paths[3],
        extra_shapes=[(paths[0], ocp.as_topods(part))],
    )
    return result.report
