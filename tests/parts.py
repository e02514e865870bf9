"""Test parts built in code, with what facetize must make of them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import cadquery as cq


@dataclass(frozen=True)
class Part:
    """A cadquery part and the number of planar faces its facetize proxy must have."""

    name: str
    build: Callable[[], cq.Workplane]
    faces: int


def box() -> cq.Workplane:
    return cq.Workplane("XY").box(40, 30, 20)


def l_prism() -> cq.Workplane:
    outline = [(0, 0), (40, 0), (40, 10), (12, 10), (12, 30), (0, 30)]
    return cq.Workplane("XY").polyline(outline).close().extrude(20)


def hex_prism_rotated() -> cq.Workplane:
    prism = cq.Workplane("XY").polygon(6, 40).extrude(25)
    return prism.rotate((0, 0, 0), (1, 0, 0), 30).rotate((0, 0, 0), (0, 1, 0), 20)


PARTS = [Part("box", box, 6), Part("l_prism", l_prism, 8), Part("hex_prism", hex_prism_rotated, 8)]
