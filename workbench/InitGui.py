"""FreeCAD GUI hook of the facetize Addon: registers the workbench.

The commands (and the pipeline behind them) are imported in ``Initialize``, when the
workbench is first activated, so FreeCAD starts as fast as without it.

FreeCAD runs this file with separate global and local namespaces, so names imported here
are not visible inside the class body or the methods: those import what they use.
"""

import FreeCADGui as Gui  # noqa: N813 (FreeCAD's own convention)

from facetize_workbench.paths import icon


class FacetizeWorkbench(Gui.Workbench):
    """The facetize workbench: planar proxies of solids, meshes and scans."""

    MenuText = "facetize"
    ToolTip = "Turn solids, meshes and voxel scans into planar CAD parts"

    def Initialize(self) -> None:  # noqa: N802 (FreeCAD's API)
        """Register the commands and set up the toolbar and the menu."""
        import importlib.util

        import FreeCAD

        from facetize_workbench import commands

        if importlib.util.find_spec("facetize") is None:
            FreeCAD.Console.PrintError(
                "facetize workbench: the facetize package is not importable in FreeCAD; "
                "run 'facetize freecad install' from a facetize installation\n"
            )

        commands.register()
        self.appendToolbar("facetize", list(commands.COMMANDS))
        self.appendMenu("&facetize", list(commands.COMMANDS))

    def Activated(self) -> None:  # noqa: N802 (FreeCAD's API)
        """Nothing to do when the workbench is switched to."""

    def Deactivated(self) -> None:  # noqa: N802 (FreeCAD's API)
        """Nothing to do when another workbench is switched to."""

    def ContextMenu(self, recipient: str) -> None:  # noqa: N802 (FreeCAD's API)
        """Offer the commands in the tree's and the 3D view's context menu."""
        from facetize_workbench import commands

        self.appendContextMenu("facetize", list(commands.COMMANDS))

    def GetClassName(self) -> str:  # noqa: N802 (FreeCAD's API)
        """Return the C++ class FreeCAD builds the workbench on."""
        return "Gui::PythonWorkbench"


FacetizeWorkbench.Icon = icon("facetize.svg")
Gui.addWorkbench(FacetizeWorkbench())
