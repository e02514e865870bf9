"""Convex polyhedra from their extended Gaussian image (Minkowski's problem).

An EGI is the list of a polyhedron's outward unit face normals and face areas. By
Minkowski's theorem it determines a convex polyhedron up to translation; `reconstruct`
rebuilds it as a `FacetModel`::

    egi = Egi(normals, areas)            # checked and closed
    polyhedron = reconstruct(egi)        # Newton (the default) or method="convex"
    polyhedron.reconstruction.vanished   # faces that did not appear (none at convergence)
    egi_of(facets)                       # the EGI of any closed FacetModel

`read_egi(path)` reads the CSV and JSON files of ``facetize egi``.
"""

from __future__ import annotations

from .io import read_egi
from .model import ClosureWarning, Egi, egi_of
from .polytope import SupportPolytope, facet_model, support_polytope
from .solve import METHODS, ConvexPolyhedron, Reconstruction, convex_proxy, reconstruct

__all__ = [
    "METHODS",
    "ClosureWarning",
    "ConvexPolyhedron",
    "Egi",
    "Reconstruction",
    "SupportPolytope",
    "convex_proxy",
    "egi_of",
    "facet_model",
    "read_egi",
    "reconstruct",
    "support_polytope",
]
