"""cadquery integration: ``import facetize.cadquery`` adds ``Workplane.facetize``.

Exactly one method is attached, and nothing else of cadquery is changed::

    import cadquery as cq
    import facetize.cadquery  # noqa: F401

    proxy = cq.Workplane().box(10, 8, 6).facetize(resolution=64)
"""

from __future__ import annotations

import cadquery as cq

from facetize.segment import ThicknessLike
from facetize.simplify import simplify


def facetize(
    self: cq.Workplane,
    resolution: int | None = None,
    pitch: float | None = None,
    thickness: ThicknessLike = (1, 1),
) -> cq.Workplane:
    """Replace the solids on the stack by their planar facetize proxy.

    Parameters
    ----------
    self : cadquery.Workplane
        The chain whose solids are replaced.
    resolution : int, optional
        Voxels along the largest extent (default 128). Exclusive with `pitch`.
    pitch : float, optional
        Voxel edge length, in model units.
    thickness : (int, int) or int or str, default (1, 1)
        Plane thickness as a multiple of the naive one.

    Returns
    -------
    cadquery.Workplane
        A new workplane whose stack holds the planar solid, chained from `self`.
    """
    result = simplify(
        self, resolution=resolution, pitch=pitch, thickness=thickness, progress=False
    )
    return self.newObject([cq.Solid(result.shape)])


cq.Workplane.facetize = facetize  # type: ignore[attr-defined]
