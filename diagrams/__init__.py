"""Scenario files (``NAME.scenario.yaml``), loaded by ``lfd_drake.sim.scenario``.

Installed as the package data ``lfd_drake.diagrams``; see :mod:`lfd_drake.resources`.
"""
