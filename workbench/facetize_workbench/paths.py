"""Where the workbench's resources are."""

from __future__ import annotations

import os

#: The folder of the SVG icons.
ICONS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "resources", "icons")


def icon(name: str) -> str:
    """Return the path of the icon file `name` (e.g. ``"facetize.svg"``)."""
    return os.path.join(ICONS, name)
