"""lfd_drake: learning from demonstration on a simulated Franka Panda in Drake.

The packaged models, scenarios, dataset definitions and weights are found through
:mod:`lfd_drake.resources`.
"""

__version__ = "0.1.0"
