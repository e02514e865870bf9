"""The facetize FreeCAD workbench package (skeleton: commands arrive with its issue)."""
