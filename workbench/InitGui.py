"""FreeCAD GUI hook of the facetize Addon: registers the workbench.

Commands are imported inside ``Initialize`` so FreeCAD starts fast; the workbench's
commands arrive with the workbench issue.
"""

import os

import FreeCADGui as Gui  # noqa: N813 (FreeCAD's own convention)

import facetize_workbench


class FacetizeWorkbench(Gui.Workbench):
    """The facetize workbench: planar proxies of solids, meshes and scans."""

    MenuText = "facetize"
    ToolTip = "Turn solids, meshes and voxel scans into planar CAD parts"
    Icon = os.path.join(
        os.path.dirname(facetize_workbench.__file__), "resources", "icons", "facetize.svg"
    )

    def Initialize(self) -> None:  # noqa: N802 (FreeCAD's API)
        """Set up toolbars and menus (none yet in this skeleton)."""

    def GetClassName(self) -> str:  # noqa: N802 (FreeCAD's API)
        """Return the C++ class FreeCAD builds the workbench on."""
        return "Gui::PythonWorkbench"


Gui.addWorkbench(FacetizeWorkbench())
