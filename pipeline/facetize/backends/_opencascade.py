"""Load OpenCascade's extension module (OCP) with the cyclic garbage collector paused.

OCP is one extension module that makes some 10^5 Python objects (classes, methods,
enums) as it loads, and the collector walks them again and again, freeing nothing:
counted by `gc.callbacks` over a whole `facetize simplify` of the 20-face part, 295
collections took 0.09 s (0.13-0.15 s of the import alone when timed on its own). With
the collector paused during the import and what it made moved straight into the oldest
generation (`gc.freeze` then `gc.unfreeze`), the same run makes 8 young collections,
0.001 s in all. `facetize.backends.ocp` imports this module before its first OCP import.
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
        # Its objects live as long as the process: straight into the oldest generation
        # (else the next young collections walk them all once more, about 0.09 s); not
        # left frozen, so that the interpreter's teardown still finalises them.
        gc.freeze()
        gc.unfreeze()
        if enabled:
            gc.enable()


load()
