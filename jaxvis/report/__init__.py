"""Reports on run directories: what ``jaxvis report`` writes (``jaxvis/commands/report.py``),
as a library, one job a module (host-side NumPy; matplotlib for the figures only).

- ``metrics.py``: the one reader of a run's ``metrics.csv``.
- ``runs.py``: run directories and sweep points read and pooled into methods.
- ``intervals.py``: estimates of multi-seed scores and their confidence intervals.
- ``significance.py``: tests of a difference, the seeds they need, Holm's correction.
- ``scores.py``: a method's final scores, curve bands and chance level.
- ``claims.py``: claims files, their tests on the methods and the verdicts.
- ``tables.py``: the Markdown tables (results, per seed, claims).
- ``figures.py``: ``curves.png`` and ``final.png``.
- ``claims/``: the shipped claims files (``kuka``, ``probe_mechanism``).

The submodules are not imported here: ``training/curves.py`` reads ``metrics.csv`` through
``metrics.py`` at the end of every run, which should not pay for SciPy.
"""
