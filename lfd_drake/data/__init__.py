"""The demonstration dataset, without Drake systems: format, storage, summaries.

- :mod:`~lfd_drake.data.format`: what one demo is (:class:`Demonstration`, its
  validation), the schema constants, the file layout, the errors;
- :mod:`~lfd_drake.data.store`: one set file (:class:`DemoSet`, atomic writes);
- :mod:`~lfd_drake.data.load`: a dataset directory (``load_dataset``,
  ``load_arrays``);
- :mod:`~lfd_drake.data.verify`: reading everything for damage (``dataset verify``);
- :mod:`~lfd_drake.data.summary`, :mod:`~lfd_drake.data.plots`: the Table 5.1
  summary and the ground-truth lid-angle plot;
- :mod:`~lfd_drake.data.spec`: dataset definitions (``datasets/*.yaml``);
- :mod:`~lfd_drake.data.features`: the feature side-car files;
  :mod:`~lfd_drake.data.feature_comparison`: Figure 6.3 from monitoring runs.

Recording a dataset is :mod:`lfd_drake.demos` (recorder, build); re-rendering side-car
features is :mod:`lfd_drake.tools.features`.
"""
