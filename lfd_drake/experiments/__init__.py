"""The experiments of the thesis, as Python functions (the command line,
``lfd-drake experiment ...``, is :mod:`lfd_drake.cli`).

- :mod:`~lfd_drake.experiments.settings`: each experiment's settings and run
  options, declared once as dataclass fields (the CLI derives its options from
  them);
- :mod:`~lfd_drake.experiments.runner`: the resumable results loop they share;
- :mod:`~lfd_drake.experiments.monitoring` (thesis chapter 6),
  :mod:`~lfd_drake.experiments.transfer` (chapter 8),
  :mod:`~lfd_drake.experiments.reinforcement` (chapter 7), each with a
  ``*_report`` module of summaries, tables and figures;
- :mod:`~lfd_drake.experiments.scenario`: the skill scenarios of
  ``scenarios/open_box.py`` / ``close_box.py``;
- :mod:`~lfd_drake.experiments.reward_ranking`: does the learned return rank
  successes above failures;
- :mod:`~lfd_drake.experiments.tasks` (the dataset read into tasks) and
  :mod:`~lfd_drake.experiments.common` (seeds, result lines, tables).

Only :mod:`lfd_drake.cli` and ``scenarios/`` import this package.
"""
