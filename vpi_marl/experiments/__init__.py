"""The paper's baseline experiment over any layers: its conditions, runner, store and report.

:mod:`~vpi_marl.experiments.config` says what runs (conditions, each a full set of
layers, on the grid), :mod:`~vpi_marl.experiments.baseline` runs it in parallel into the
results store (:mod:`~vpi_marl.experiments.store`), and
:mod:`~vpi_marl.experiments.results` turns the store into exports, the figures
(:mod:`~vpi_marl.experiments.figures`) and the report
(:mod:`~vpi_marl.experiments.report`).
"""
