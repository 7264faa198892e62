"""Dataset definitions (``NAME.yaml``), read by ``lfd_drake.data.spec``.

Installed as the package data ``lfd_drake.datasets``; see :mod:`lfd_drake.resources`.
"""
