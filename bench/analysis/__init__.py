"""Numbers computed from runs: pure functions, no files.

:mod:`~bench.analysis.metrics` defines every per-run metric (a function of a
trace and the control-grid statistics), :mod:`~bench.analysis.path` the
whole-mission ones (the distance to the reference path, the acquisition, the
energy), :mod:`~bench.analysis.score` the leaderboard's per-run score
(``mission_score``) and the beyond-limit marks; :mod:`~bench.analysis.table` builds the
metrics table from ``(trace, summary)`` pairs; :mod:`~bench.analysis.claims`
holds the paper's claims as data and judges runs against them. The harness
uses the metric definitions online (sweeps keep no traces), so this room sits
below :mod:`bench.sim`.
"""
