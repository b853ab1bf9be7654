"""Work built on the harness.

:mod:`~bench.studies.matrix`: the benchmark matrix of ``bench run`` (plan in
:mod:`~bench.studies.plan`, simulate in :mod:`~bench.studies.batches`, write the results folder); :mod:`~bench.studies.sweep`: seeded Monte
Carlo sweeps (the sweep file in :mod:`~bench.studies.sweep_spec`, the summary in
:mod:`~bench.studies.sweep_summary`); :mod:`~bench.studies.tune`: gain tuning; :mod:`~bench.studies.perf`:
the speed benchmark.
"""
