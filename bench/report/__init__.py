"""Tables, figures and the results page, regenerated from a results folder.

:mod:`~bench.report.build` writes a report (``bench report``);
:mod:`~bench.report.tables` the markdown tables, :mod:`~bench.report.figures` the
paper's figures for every case x disturbance (their vocabulary in
:mod:`~bench.report.figure_style`, the builder of each kind in
:mod:`~bench.report.figure_kinds`), :mod:`~bench.report.page` the
results page ``README.md``.
"""
