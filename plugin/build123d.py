"""build123d integration: ``facetize.build123d.facetize(shape) -> Solid``.

Nothing of build123d is patched::

    from build123d import Box
    from facetize.build123d import facetize

    proxy = facetize(Box(10, 8, 6), resolution=64)
"""

from __future__ import annotations

from typing import Any

import build123d

from facetize.segment import ThicknessLike
from facetize.simplify import simplify


def facetize(
    shape: Any,
    resolution: int | None = None,
    pitch: float | None = None,
    thickness: ThicknessLike = (1, 1),
) -> build123d.Solid:
    """Return the planar facetize proxy of a build123d shape as a build123d `Solid`.

    Parameters
    ----------
    shape : build123d.Shape
        A solid, part or compound of solids.
    resolution : int, optional
        Voxels along the largest extent (default 128). Exclusive with `pitch`.
    pitch : float, optional
        Voxel edge length, in model units.
    thickness : (int, int) or int or str, default (1, 1)
        Plane thickness as a multiple of the naive one.
    """
    result = simplify(
        shape, resolution=resolution, pitch=pitch, thickness=thickness, progress=False
    )
    return build123d.Solid(result.shape)
