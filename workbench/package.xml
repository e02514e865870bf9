<?xml version="1.0" encoding="UTF-8" standalone="no" ?>
<package format="1" xmlns="https://wiki.freecad.org/Package_Metadata">
  <name>facetize</name>
  <description>Turn solids, meshes and voxel scans into light, exact, planar CAD parts.</description>
  <version>0.1.0</version>
  <date>2026-12-14</date>
  <maintainer email="dev@facetize.invalid">facetize developers</maintainer>
  <license file="LICENSE">MIT</license>
  <content>
    <workbench>
      <name>facetize</name>
      <classname>FacetizeWorkbench</classname>
      <subdirectory>./</subdirectory>
      <icon>facetize_workbench/resources/icons/facetize.svg</icon>
      <freecadmin>0.20.0</freecadmin>
    </workbench>
  </content>
</package>
