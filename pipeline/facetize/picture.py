"""Side-by-side pictures of an input mesh and its facet model (pyvista, off-screen).

pyvista (and VTK) are imported only inside the functions that draw.
"""

from __future__ import annotations

import colorsys
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError, OutputError
from .types import FacetModel, Mesh, plane_basis

log = logging.getLogger(__name__)

WINDOW_SIZE = (1600, 800)
INPUT_COLOUR = (0.72, 0.72, 0.72)
#: Angle (degrees) above which an input mesh edge is drawn as a feature edge.
FEATURE_ANGLE = 30.0
_GOLDEN = 0.618033988749895


def face_colours(count: int) -> np.ndarray:
    """Return (count, 3) uint8 distinct colours (golden-ratio hues, alternating shades).

    Parameters
    ----------
    count : int
        How many colours.
    """
    hues = (np.arange(count) * _GOLDEN) % 1.0
    saturations = 0.45 + 0.2 * (np.arange(count) % 2)
    values = 0.95 - 0.1 * (np.arange(count) % 3)
    colours = [colorsys.hsv_to_rgb(*hsv) for hsv in zip(hues, saturations, values)]
    return (np.array(colours, dtype=np.float64).reshape(-1, 3) * 255).round().astype(np.uint8)


def _triangulate_with_holes(points: np.ndarray, loops: list[np.ndarray]) -> np.ndarray:
    """Triangulate planar 2D loops (outer first, holes opposite) with VTK's contour filler.

    Parameters
    ----------
    points : (n, 2) float64
        Projected loop vertices, all loops concatenated.
    loops : list of (k,) int64
        Indices into `points` of each loop.

    Returns
    -------
    (t, 3) int64
        Triangles as indices into `points`.
    """
    import pyvista as pv
    from vtkmodules.vtkFiltersGeneral import vtkContourTriangulator

    lines = np.concatenate([np.concatenate([[len(loop) + 1], loop, loop[:1]]) for loop in loops])
    flat = np.column_stack([points, np.zeros(len(points))])
    contours = pv.PolyData(flat, lines=lines.astype(np.int64))
    filler = vtkContourTriangulator()
    filler.SetInputData(contours)
    filler.Update()
    filled = pv.wrap(filler.GetOutput()).triangulate()
    if filled.n_points != len(points) or filled.n_cells == 0:
        raise InputError("a face with holes could not be triangulated for the picture")
    return np.asarray(filled.faces).reshape(-1, 4)[:, 1:].astype(np.int64)


def _local_loops(facets: FacetModel, index: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """Return face `index` projected on its plane: (n, 2) points and per-loop indices."""
    loops = facets.faces[index]
    basis = plane_basis(facets.planes[index, :3] / np.linalg.norm(facets.planes[index, :3]))
    local = facets.vertices[np.concatenate(loops)] @ basis.T
    starts = np.cumsum([0] + [len(loop) for loop in loops[:-1]])
    return local, [np.arange(len(loop)) + start for loop, start in zip(loops, starts)]


def _is_convex(points: np.ndarray) -> bool:
    """Whether the (k, 2) polygon turns the same way at every corner."""
    edges = np.roll(points, -1, axis=0) - points
    following = np.roll(edges, -1, axis=0)
    turns = edges[:, 0] * following[:, 1] - edges[:, 1] * following[:, 0]
    return bool((turns >= 0).all() or (turns <= 0).all())


def _face_cells(facets: FacetModel, index: int) -> list[np.ndarray]:
    """Return the cells drawing face `index`: one polygon if convex, else triangles."""
    loops = facets.faces[index]
    local, local_loops = _local_loops(facets, index)
    if len(loops) == 1 and _is_convex(local):
        return [loops[0]]
    return list(np.concatenate(loops)[_triangulate_with_holes(local, local_loops)])


def facet_polydata(facets: FacetModel) -> Any:
    """Return a pyvista PolyData of the facets, one ``face`` cell-data id per facet.

    Convex hole-free faces are single polygon cells; the others are triangulated.

    Parameters
    ----------
    facets : FacetModel
        The model to draw.

    Returns
    -------
    pyvista.PolyData
        Cells carry ``face`` (int64) and ``colour`` ((c, 3) uint8) cell data.
    """
    import pyvista as pv

    if len(facets) == 0:
        raise InputError("the facet model has no faces to draw")
    cells: list[np.ndarray] = []
    owners: list[int] = []
    for index in range(len(facets)):
        polygons = _face_cells(facets, index)
        cells.extend(polygons)
        owners.extend([index] * len(polygons))
    flat = np.concatenate([np.concatenate([[len(cell)], cell]) for cell in cells])
    poly = pv.PolyData(facets.vertices.copy(), faces=flat.astype(np.int64))
    poly.cell_data["face"] = np.array(owners, dtype=np.int64)
    poly.cell_data["colour"] = face_colours(len(facets))[poly.cell_data["face"]]
    return poly


def facet_edges(facets: FacetModel) -> Any:
    """Return a pyvista PolyData of every loop of every facet, as closed lines."""
    import pyvista as pv

    loops = [loop for face in facets.faces for loop in face]
    lines = np.concatenate([np.concatenate([[len(loop) + 1], loop, loop[:1]]) for loop in loops])
    return pv.PolyData(facets.vertices.copy(), lines=lines.astype(np.int64))


def mesh_polydata(mesh: Mesh) -> Any:
    """Return a pyvista PolyData of a triangle mesh."""
    import pyvista as pv

    cells = np.column_stack([np.full(len(mesh.triangles), 3), mesh.triangles])
    return pv.PolyData(mesh.vertices.copy(), faces=cells.ravel().astype(np.int64))


def _draw_input(plotter: Any, mesh: Mesh, title: str) -> None:
    plotter.subplot(0, 0)
    surface = mesh_polydata(mesh)
    plotter.add_mesh(surface, color=INPUT_COLOUR, smooth_shading=False)
    edges = surface.extract_feature_edges(
        feature_angle=FEATURE_ANGLE,
        boundary_edges=True,
        manifold_edges=False,
        non_manifold_edges=True,
    )
    if edges.n_cells:
        plotter.add_mesh(edges, color="black", line_width=1.5)
    plotter.add_text(f"{title}: {len(mesh.triangles)} triangles", font_size=14, color="black")


def _draw_facets(plotter: Any, facets: FacetModel, title: str) -> None:
    plotter.subplot(0, 1)
    plotter.add_mesh(facet_polydata(facets), scalars="colour", rgb=True, smooth_shading=False)
    plotter.add_mesh(facet_edges(facets), color="black", line_width=2.0)
    plotter.add_text(f"{title}: {len(facets)} faces", font_size=14, color="black")


def _prefer_headless_egl() -> None:
    """Without a display, ask VTK for an EGL window before it tries X and warns.

    VTK reads the variable when it makes its first render window; a value the user set
    is kept.
    """
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


def render_comparison(
    mesh: Mesh,
    facets: FacetModel,
    path: str | Path,
    *,
    title_left: str = "input",
    title_right: str = "facetize",
) -> None:
    """Write a PNG of the input mesh (left, grey) beside the facet model (right, coloured).

    Parameters
    ----------
    mesh : Mesh
        The input surface, drawn in neutral grey with its feature edges.
    facets : FacetModel
        The result, each face a distinct colour, face loops in black.
    path : str or Path
        The PNG to write (1600 x 800 pixels).
    title_left, title_right : str
        Labels, followed by the triangle and face counts.

    Raises
    ------
    OutputError
        When the picture cannot be written.
    """
    _prefer_headless_egl()
    import pyvista as pv

    plotter = pv.Plotter(off_screen=True, shape=(1, 2), window_size=list(WINDOW_SIZE))
    try:
        plotter.set_background("white")
        _draw_input(plotter, mesh, title_left)
        _draw_facets(plotter, facets, title_right)
        plotter.link_views()
        plotter.view_isometric()
        plotter.reset_camera()
        plotter.screenshot(str(path))
    except OSError as error:
        raise OutputError(f"{path}: could not write the picture ({error})") from error
    finally:
        plotter.close()
    log.debug("wrote %s", path)
