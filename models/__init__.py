"""The station's models (SDF, model directives): ``package://lfd_drake/...``.

Installed as the package data ``lfd_drake.models``; see :mod:`lfd_drake.resources`.
"""
