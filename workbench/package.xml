<?xml version="1.0" encoding="UTF-8" standalone="no" ?>
<package format="1" xmlns="https://wiki.freecad.org/Package_Metadata">
  <name>facetize</name>
  <description>Turn solids, meshes and voxel scans into light, exact, planar CAD parts: one planar face per exact digital plane, as parametric Part features.</description>
  <version>0.1.0</version>
  <date>2026-12-14</date>
  <maintainer email="dev@facetize.invalid">facetize developers</maintainer>
  <license file="LICENSE">MIT</license>
  <tag>mesh</tag>
  <tag>simplification</tag>
  <tag>reverse engineering</tag>
  <tag>voxel</tag>
  <depend type="python">numpy</depend>
  <content>
    <workbench>
      <name>facetize</name>
      <classname>FacetizeWorkbench</classname>
      <subdirectory>./</subdirectory>
      <icon>facetize_workbench/resources/icons/facetize.svg</icon>
      <freecadmin>0.20.0</freecadmin>
      <pythonmin>3.9</pythonmin>
    </workbench>
  </content>
</package>
