"""The voxel walls of small cavities the planes lost, as shells of their own.

A cavity of a few voxels whose walls the segments mix (a digital plane takes surfels of
two walls, or the walls are too small to be segments) can be sealed by the cell labels
even with the planes of its box (`facet.cavity_planes`): on DGtal's lobster five flat
cavities of 8-9 voxels, one voxel thick, were still lost. Their walls are planar pieces: the
voxel faces of the cavity, merged per plane. Where such a wall lies inside the result's
material, clear of every face, it is added as the cavity's shell: exactly the voxels'
cavity, one face per planar piece of its wall.
"""

from __future__ import annotations

import numpy as np

from .types import DIRECTIONS, FacetModel, Surfels, VoxelGrid, inside_loops, plane_bases

#: A wall is added only where no face of the result comes within this many voxels of its
#: cavity's voxels (the backends build the shells from shared vertices, without sewing:
#: any clearance keeps the faces apart; this one keeps a sliver of material visible).
WALL_CLEARANCE = 0.1

#: Offset of the parity ray's start from a voxel centre, in voxels (off every plane the
#: voxels' faces or a cavity's box could put a face on).
RAY_START = np.array([0.0123, 0.0234, 0.0345])


def wall_shell(surface: Surfels, wall: np.ndarray, segment: int) -> FacetModel | None:
    """Return the voxel faces of the surfels `wall` as one closed polyhedral shell.

    The faces of the surfels (each the square between its inner and outer voxel,
    oriented outward from the material) are merged per plane into polygons, outer loop
    then holes, and the points where every face through them runs straight are dropped.

    Parameters
    ----------
    surface : Surfels
        The digital surface.
    wall : (n,) bool
        The surfels of one component of it.
    segment : int
        The `FacetModel.segments` value of every face.

    Returns
    -------
    FacetModel or None
        The shell, in model units; ``None`` where the squares do not close into one
        2-manifold shell (sheets of the wall meeting at an edge of the voxels).
    """
    voxel = surface.voxel[wall].astype(np.int64)
    direction = surface.direction[wall].astype(np.int64)
    return _squares_shell(surface.grid, voxel, direction, segment)


def _squares_shell(
    grid: VoxelGrid, voxel: np.ndarray, direction: np.ndarray, segment: int
) -> FacetModel | None:
    """Return the squares of the surfels ``(voxel, direction)`` as one closed shell.

    See `wall_shell`; `None` where they close into no single 2-manifold shell.
    """
    if len(voxel) == 0:
        return None
    corners = _squares(voxel, direction)
    positions, ids = np.unique(corners.reshape(-1, 3), axis=0, return_inverse=True)
    ids = ids.reshape(-1, 4)
    faces, normals = [], []
    planes = np.column_stack([direction, _levels(voxel, direction)])
    for key in np.unique(planes, axis=0):
        members = np.flatnonzero((planes == key).all(axis=1))
        loops = _plane_loops(ids[members], positions, int(key[0]))
        for face in _nest(loops, positions, int(key[0])):
            faces.append(face)
            normals.append(DIRECTIONS[key[0]])
    faces = _without_straight_points(faces, positions)
    used = np.unique(np.concatenate([loop for face in faces for loop in face]))
    remap = np.full(len(positions), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    xyz = grid.to_model(2 * positions[used])
    faces = [[remap[loop] for loop in face] for face in faces]
    normal = np.asarray(normals, dtype=np.float64)
    offsets = -np.einsum("ij,ij->i", normal, xyz[[face[0][0] for face in faces]])
    planes = np.column_stack([normal, offsets])
    shell = FacetModel(xyz, faces, planes, np.full(len(faces), segment))
    if not shell.is_watertight() or len(shell.shells()) != 1:
        return None
    return shell


def _levels(voxel: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Return the corner index, along its axis, of the plane of each surfel's square."""
    axis = direction // 2
    return voxel[np.arange(len(voxel)), axis] + (direction % 2 == 0)


def _squares(voxel: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Return the (n, 4, 3) corner indices of each surfel's square.

    Counter-clockwise seen from outside (from the outer voxel).
    """
    n = len(voxel)
    axis = direction // 2
    base = voxel.copy()
    base[np.arange(n), axis] = _levels(voxel, direction)
    # (b, c) follow `axis` cyclically, so e_b x e_c = e_axis: counter-clockwise in (b, c)
    # seen from +axis; the squares of negative directions run the other way.
    steps = np.array([[0, 0], [1, 0], [1, 1], [0, 1]])
    ring = np.where((direction % 2 == 0)[:, None, None], steps, steps[::-1])
    corners = np.repeat(base[:, None, :], 4, axis=1)
    for k, offset in enumerate((1, 2)):
        other = (axis + offset) % 3
        corners[np.arange(n)[:, None], np.arange(4), other[:, None]] += ring[:, :, k]
    return corners


def _plane_loops(squares: np.ndarray, positions: np.ndarray, direction: int) -> list[list[int]]:
    """Return the boundary loops of the union of `squares`, each as its vertex ids.

    `squares` are rows of 4 vertex ids, counter-clockwise seen from outside along
    `direction`; `positions` the vertices' integer coordinates. Where two squares touch
    at a corner only, two boundary edges leave that vertex: each loop takes the one
    turning most to the left, so that the two squares' loops stay apart (touching at the
    vertex).
    """
    start = squares.ravel()
    end = np.roll(squares, -1, axis=1).ravel()
    edges = set(zip(start.tolist(), end.tolist()))
    boundary = sorted((a, b) for a, b in edges if (b, a) not in edges)
    leaving: dict[int, list[int]] = {}
    for a, b in boundary:
        leaving.setdefault(a, []).append(b)
    normal = DIRECTIONS[direction]

    def turn(a: int, at: int, b: int) -> int:
        """Return the turn at `at` from `a` to `b` about the normal: 1 left, -1 right."""
        bend = np.cross(positions[at] - positions[a], positions[b] - positions[at])
        return int(np.sign(bend @ normal))

    # Each boundary edge is followed by the leftmost edge leaving its end: a cycle of
    # these is a loop (at a corner contact the two incoming edges take different ones).
    following = {(a, b): (b, max(leaving[b], key=lambda c: turn(a, b, c))) for a, b in boundary}
    loops = []
    while following:
        first = next(iter(following))
        loop, edge = [], first
        while True:
            loop.append(edge[0])
            edge = following.pop(edge)
            if edge == first:
                break
        loops.append(loop)
    return loops


def _nest(loops: list[list[int]], positions: np.ndarray, direction: int) -> list[list]:
    """Group the loops of one plane into faces: each outer loop with the holes inside it.

    Outer loops run counter-clockwise seen from outside (a positive area along the
    plane's normal), holes clockwise; a hole goes to the smallest outer loop holding it.
    """
    axis = direction // 2
    frame = [(axis + 1) % 3, (axis + 2) % 3]
    sign = 1 if direction % 2 == 0 else -1
    flat = [positions[loop][:, frame].astype(np.float64) for loop in loops]

    def area(p: np.ndarray) -> float:
        q = np.roll(p, -1, axis=0)
        return 0.5 * float((p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]).sum()) * sign

    areas = [area(p) for p in flat]
    outer = sorted((n for n in range(len(loops)) if areas[n] > 0), key=lambda n: areas[n])
    faces = {n: [np.asarray(loops[n], dtype=np.int64)] for n in outer}
    for n in (n for n in range(len(loops)) if areas[n] < 0):
        # The midpoint of a hole's edge lies on no other loop (loops share no edge, at
        # most a corner), so strictly inside or outside each outer loop.
        probe = (flat[n][:1] + flat[n][1:2]) / 2
        holder = next(m for m in outer if inside_loops(probe, [flat[m]])[0])
        faces[holder].append(np.asarray(loops[n], dtype=np.int64))
    return [faces[n] for n in outer]


def _without_straight_points(
    faces: list[list[np.ndarray]], positions: np.ndarray
) -> list[list[np.ndarray]]:
    """Drop the vertices at which every loop through them runs straight on.

    Such a vertex lies inside the one edge two faces share (a face straight at a vertex
    shares both its edges there with one other face, which then runs straight too), so
    both loops lose it and still share that edge. `positions` are the vertices' integer
    coordinates.
    """
    bent = np.zeros(len(positions), dtype=bool)
    for face in faces:
        for loop in face:
            back = positions[loop] - positions[np.roll(loop, 1)]
            ahead = positions[np.roll(loop, -1)] - positions[loop]
            bent[loop[np.cross(back, ahead).any(axis=1)]] = True
    return [[loop[bent[loop]] for loop in face] for face in faces]


def meets_box(model: FacetModel, face: int, low: np.ndarray, high: np.ndarray) -> bool:
    """Whether the outer loop of `face` of `model` meets the box ``[low, high]``.

    The loop is clipped by the box's six half-spaces (Sutherland and Hodgman); its holes
    are ignored, so a face whose hole holds the box still counts as meeting it.
    """
    polygon = model.vertices[model.faces[face][0]]
    for axis in range(3):
        for bound, side in ((low[axis], 1.0), (high[axis], -1.0)):
            if len(polygon) == 0:
                return False
            inside = side * (polygon[:, axis] - bound)
            following = np.roll(polygon, -1, axis=0)
            ahead = np.roll(inside, -1)
            kept = []
            for p, q, a, b in zip(polygon, following, inside, ahead):
                if a >= 0:
                    kept.append(p)
                if (a >= 0) != (b >= 0):
                    kept.append(p + (q - p) * (a / (a - b)))
            polygon = np.array(kept).reshape(-1, 3)
    return len(polygon) > 0


def clear_of_faces(model: FacetModel, low: np.ndarray, high: np.ndarray) -> bool:
    """Whether no face of `model` meets any of the boxes ``[low[i], high[i]]``.

    `low` and `high` are (b, 3) corners, in model units.
    """
    face_low, face_high = model.face_boxes
    for lo, hi in zip(low, high):
        near = np.flatnonzero(((face_low <= hi) & (face_high >= lo)).all(axis=1))
        if any(meets_box(model, int(f), lo, hi) for f in near):
            return False
    return True


def inside_solid(model: FacetModel, point: np.ndarray) -> bool:
    """Whether `point` lies inside the closed `model`: odd crossings of rays along +x and -x.

    Both rays must say so (they agree unless one grazes an edge, which the start off the
    planes a voxel model's faces lie on makes unlikely, see `RAY_START`: a wall taken
    for inside where it is not would be a cavity in no solid). The point must not lie on
    a face.
    """
    return all(_odd_crossings(model, point, sign) for sign in (1.0, -1.0))


def _odd_crossings(model: FacetModel, point: np.ndarray, sign: float) -> bool:
    """Whether the ray from `point` along ``sign`` x crosses the faces an odd number of times."""
    face_low, face_high = model.face_boxes
    y, z = point[1], point[2]
    ahead = face_high[:, 0] > point[0] if sign > 0 else face_low[:, 0] < point[0]
    ahead &= (face_low[:, 1] <= y) & (face_high[:, 1] >= y)
    ahead &= (face_low[:, 2] <= z) & (face_high[:, 2] >= z)
    crossings = 0
    for f in np.flatnonzero(ahead):
        normal, offset = model.planes[f, :3], model.planes[f, 3]
        if abs(normal[0]) < 1e-12:
            continue  # parallel to the ray
        t = -(normal @ point + offset) / (sign * normal[0])
        if t <= 0:
            continue
        hit = point + np.array([sign * t, 0.0, 0.0])
        frame = plane_bases((normal / np.linalg.norm(normal))[None])[0]
        loops = [model.vertices[loop] @ frame.T for loop in model.faces[f]]
        crossings += bool(inside_loops((hit @ frame.T)[None], loops)[0])
    return crossings % 2 == 1


def joined(model: FacetModel, other: FacetModel) -> FacetModel:
    """Return the faces of `model` then those of `other` (vertices not shared)."""
    shift = len(model.vertices)
    return FacetModel(
        np.vstack([model.vertices, other.vertices]),
        model.faces + [[loop + shift for loop in face] for face in other.faces],
        np.vstack([model.planes, other.planes]),
        np.concatenate([model.segments, other.segments]),
    )


def hollow_voxels(surface: Surfels, wall: np.ndarray) -> np.ndarray:
    """Return the (k, 3) distinct outer voxels of the surfels `wall` (a cavity's voxels)."""
    outer = surface.voxel[wall].astype(np.int64) + DIRECTIONS[surface.direction[wall]]
    return np.unique(outer, axis=0)


def boundary_surfels(hollow: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the surfels around the voxels `hollow`: (k, 3) inner voxels, (k,) directions.

    Each face of a voxel of `hollow` whose neighbour across it is not in `hollow` is the
    surfel of that neighbour (taken for material) pointing into the voxel.
    """
    cells = {tuple(v) for v in hollow.tolist()}
    voxel, direction = [], []
    for v in hollow.tolist():
        for d, step in enumerate(DIRECTIONS.tolist()):
            beyond = (v[0] + step[0], v[1] + step[1], v[2] + step[2])
            if beyond not in cells:
                voxel.append(beyond)
                direction.append(d ^ 1)  # directions come in opposite pairs 2a, 2a + 1
    return np.array(voxel, dtype=np.int64).reshape(-1, 3), np.array(direction, dtype=np.int64)


def _pinch(cells: set[tuple[int, int, int]]) -> list[tuple[int, int, int]]:
    """Return the cells that would open the first pinch of `cells`, or none if it has none.

    A pinch is where the union of the cells' cubes is no 2-manifold (the critical
    configurations of well-composed sets, Latecki): a 2x2 square of cells whose two
    diagonals differ, one in `cells` and one not, or a 2x2x2 block where two opposite
    corners are alone, in or out of `cells`. The squares come first, then the blocks,
    each in increasing order of its lowest cell; the cells offered are those of the
    pinch not in `cells`.
    """
    pts = np.array(sorted(cells), dtype=np.int64)
    low = pts.min(axis=0) - 1
    dense = np.zeros(tuple(pts.max(axis=0) - low + 2), dtype=bool)
    dense[tuple((pts - low).T)] = True
    nx, ny, nz = (n - 1 for n in dense.shape)
    # The cell at each corner (i, j, k) of every block, blocks by their lowest cell.
    corner = {
        (i, j, k): dense[i : nx + i, j : ny + j, k : nz + k]
        for i in (0, 1)
        for j in (0, 1)
        for k in (0, 1)
    }

    def cells_of(base: np.ndarray, offsets) -> list[tuple[int, int, int]]:
        found = [tuple(int(c) for c in base + low + np.array(o)) for o in offsets]
        return [c for c in found if c not in cells]

    unit = [(1, 0, 0), (0, 1, 0), (0, 0, 1)]
    for axis in range(3):
        # The squares normal to `axis` through each block's lowest cell (the padding
        # holds no cell, so these are all the squares that meet `cells`).
        a, b = (unit[o] for o in range(3) if o != axis)
        ab = tuple(p + q for p, q in zip(a, b))
        c00, c11, c01, c10 = corner[(0, 0, 0)], corner[ab], corner[a], corner[b]
        where = np.argwhere((c00 == c11) & (c01 == c10) & (c00 != c01))
        if len(where):
            return cells_of(where[0], [(0, 0, 0), a, b, ab])
    count = sum(m.astype(np.int64) for m in corner.values())
    for i, j, k in ((0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)):
        near, far = corner[(i, j, k)], corner[(1 - i, 1 - j, 1 - k)]
        where = np.argwhere(((count == 2) & near & far) | ((count == 6) & ~near & ~far))
        if len(where):
            return cells_of(where[0], list(corner))
    return []


def opened_up(grid: VoxelGrid, hollow: np.ndarray) -> np.ndarray | None:
    """Return `hollow` with voxels of material added until its cubes form a 2-manifold.

    Each pinch (see `_pinch`) takes the set voxel of those that open it with the most
    faces on the cavity (ties: the smallest); at most ``len(hollow)`` voxels are added.

    Parameters
    ----------
    grid : VoxelGrid
        The voxels (the added ones must be set in it).
    hollow : (k, 3) int
        A cavity's voxels.

    Returns
    -------
    (m, 3) int64 or None
        `hollow`, then the added voxels; ``None`` where a pinch has no set voxel to open
        it or more than ``len(hollow)`` would be needed.
    """
    cells = {tuple(v) for v in np.asarray(hollow, dtype=np.int64).tolist()}
    added: list[tuple[int, int, int]] = []
    while pinch := _pinch(cells):
        material = grid.is_set(np.array(pinch))
        options = [c for c, m in zip(pinch, material) if m]
        if not options or len(added) == len(hollow):
            return None
        best = min(options, key=lambda c: (-_faces_on(c, cells), c))
        cells.add(best)
        added.append(best)
    return np.vstack([hollow, np.array(added, dtype=np.int64).reshape(-1, 3)])


def _faces_on(cell: tuple[int, int, int], cells: set[tuple[int, int, int]]) -> int:
    """Return how many of the six neighbours of `cell` across a face are in `cells`."""
    x, y, z = cell
    return sum((x + dx, y + dy, z + dz) in cells for dx, dy, dz in DIRECTIONS.tolist())


def cavity_wall(
    model: FacetModel, surface: Surfels, wall: np.ndarray, genus: int, segment: int
) -> FacetModel | None:
    """Return the voxel wall of a cavity as a shell to add to `model`, where it fits.

    It fits where it is one 2-manifold shell of the cavity's `genus` (`wall_shell`),
    lies inside `model`'s material and no face of `model` comes within `WALL_CLEARANCE`
    voxels of the cavity's voxels. A wall meeting itself at an edge or a vertex (two
    of the cavity's voxels touch there only) is the wall of the cavity opened up there
    by a voxel of material (`opened_up`), when its voxels are the whole cavity: a
    B-rep shell cannot pinch, and a voxel more of cavity is within the bound.

    Parameters
    ----------
    model : FacetModel
        A closed model of the voxels that has no shell for this cavity.
    surface : Surfels
        The digital surface.
    wall : (n,) bool
        The surfels of the cavity's wall (one component of `surface`).
    genus : int
        The component's genus.
    segment : int
        The `FacetModel.segments` value of the wall's faces.

    Returns
    -------
    FacetModel or None
        The wall's shell (its own vertices), or ``None`` where it does not fit.
    """
    grid = surface.grid
    hollow = hollow_voxels(surface, wall)
    shell = wall_shell(surface, wall, segment)
    if shell is None and _is_whole_cavity(surface, wall, hollow):
        opened = opened_up(grid, hollow)
        if opened is not None:
            hollow = opened
            shell = _squares_shell(grid, *boundary_surfels(hollow), segment)
    if shell is None or shell.shell_genera() != [genus]:
        return None
    low = grid.origin + (hollow - WALL_CLEARANCE) * grid.pitch
    high = grid.origin + (hollow + 1 + WALL_CLEARANCE) * grid.pitch
    if not clear_of_faces(model, low, high):
        return None
    start = grid.origin + (hollow[0] + 0.5 + RAY_START) * grid.pitch
    return shell if inside_solid(model, start) else None


def _is_whole_cavity(surface: Surfels, wall: np.ndarray, hollow: np.ndarray) -> bool:
    """Whether the surfels around the voxels `hollow` are exactly those of `wall`.

    (Else the cavity has voxels no surfel of its wall faces: it is thicker.)
    """
    voxel, direction = boundary_surfels(hollow)
    around = {(*v, d) for v, d in zip(voxel.tolist(), direction.tolist())}
    mine = zip(surface.voxel[wall].tolist(), surface.direction[wall].tolist())
    return around == {(*v, int(d)) for v, d in mine}
