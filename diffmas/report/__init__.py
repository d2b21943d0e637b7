"""What a run leaves for a person: its metrics as ``metrics.json`` holds them
(:mod:`~diffmas.report.metrics`), the PNG plots (:mod:`~diffmas.report.plots`,
:mod:`~diffmas.report.obstacle_plots`) and the worker process that draws them while the
run goes (:mod:`~diffmas.report.plot_worker`), and the JSON writer (:mod:`~diffmas.report.output`).

May import :mod:`diffmas.runs`, :mod:`diffmas.scenario`, :mod:`diffmas.exits` and the cores.
"""
