"""Segmentation stage: `Surfels` -> `Segmentation` into exact digital planes."""

from __future__ import annotations

from fractions import Fraction
from typing import Union

import numpy as np

from . import _core
from .errors import InputError
from .types import Segmentation, Surfels, Thickness

ThicknessLike = Union[Thickness, int, str, Fraction]


def _is_integer(value: object) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def parse_thickness(thickness: ThicknessLike) -> Thickness:
    """Return a thickness as a reduced pair ``(p, q)`` of positive integers, ``p / q >= 1``.

    Parameters
    ----------
    thickness : (int, int) or int or str or Fraction
        A multiple of the naive plane thickness: ``(3, 2)``, ``2``, ``"3/2"``.

    Raises
    ------
    InputError
        If it is not a positive rational at least 1.
    """
    try:
        if isinstance(thickness, tuple):
            p, q = thickness
            if not all(_is_integer(x) for x in (p, q)):
                raise ValueError
            value = Fraction(int(p), int(q))
        elif isinstance(thickness, bool):
            raise ValueError
        else:
            value = Fraction(thickness)
    except (ValueError, ZeroDivisionError, TypeError):
        raise InputError(
            f"thickness must be an integer or a fraction like 3/2, got {thickness!r}"
        ) from None
    if value < 1:
        raise InputError(f"thickness must be at least 1 (the naive plane), got {thickness!r}")
    if value.numerator > 2**20 or value.denominator > 2**20:
        raise InputError(f"thickness {thickness!r} has too large a numerator or denominator")
    return (value.numerator, value.denominator)


def segment_planes(surfels: Surfels, *, thickness: ThicknessLike = (1, 1)) -> Segmentation:
    """Segment a digital surface into pieces of digital planes, largest planes first.

    Parameters
    ----------
    surfels : Surfels
        The digital surface.
    thickness : (int, int) or int or str, default (1, 1)
        Plane thickness as a multiple ``p / q`` of the naive one (thicker for noisy data).

    Returns
    -------
    Segmentation
        A label per surfel; per segment its exact digital plane and its fitted plane.

    Examples
    --------
    >>> import numpy as np
    >>> from facetize import VoxelGrid, surfels, segment_planes
    >>> occupancy = np.zeros((6, 6, 6), bool); occupancy[1:5, 1:5, 1:4] = True
    >>> len(segment_planes(surfels(VoxelGrid(np.zeros(3), 1.0, occupancy))))
    6
    """
    p, q = parse_thickness(thickness)
    labels, normals, offsets, digital, bounds, sizes = _core.segment_planes(
        surfels.voxel, surfels.direction, surfels.neighbours, p, q
    )
    return Segmentation(
        surfels, labels, normals, offsets, digital, bounds, sizes.astype(np.int64), (p, q)
    )
