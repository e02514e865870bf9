"""FreeCAD start-up hook of the facetize Addon (no GUI: runs in freecadcmd too)."""
