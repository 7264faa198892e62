"""Learning code: plain Python/torch/hmmlearn classes, free of Drake.

Each model follows a scikit-learn-like ``fit`` / ``transform`` / ``score`` API and
keeps its learned attributes in names ending with ``_``.
"""
