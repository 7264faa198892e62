<?xml version="1.0"?>
<package format="2">
  <name>lfd_drake</name>
  <version>0.1.0</version>
  <description>Models and directives for lfd_drake (table, hinged-lid boxes).</description>
  <maintainer email="noreply@example.com">lfd_drake</maintainer>
  <license>BSD-3-Clause</license>
</package>
