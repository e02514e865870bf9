"""FreeCAD start-up hook of the facetize Addon (no GUI: runs in freecadcmd too).

FreeCAD puts this folder on ``sys.path``, so ``import facetize_workbench`` works in
``freecadcmd`` scripts and macros; `facetize freecad install` also puts the ``facetize``
package here. Nothing is imported now, so FreeCAD starts as fast as without the Addon.
"""
