"""Load OpenCascade's extension module (OCP) with the cyclic garbage collector paused.

OCP is one extension module that makes some 10^5 Python objects (classes, methods,
enums) as it loads, and the collector runs over them again and again, freeing nothing:
timed by `gc.callbacks`, 287 collections took 0.13-0.15 s of a 1.5-1.9 s import on a
2-core VM (numpy and facetize imported first, as `facetize simplify` does).
`facetize.backends.ocp` imports this module before its first OCP import.
"""

from __future__ import annotations

import gc


def load() -> None:
    """Import OCP (a no-op once it is loaded), the collector paused meanwhile."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        import OCP  # noqa: F401
    finally:
        if enabled:
            gc.enable()


load()
