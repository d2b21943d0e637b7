"""Sweeps: many scenario runs and one comparison table. The sweep file
(:mod:`~diffmas.sweep.schema`) and its plan (:mod:`~diffmas.sweep.plan`), its runs on this
machine (:mod:`~diffmas.sweep.local`) or on a Dask cluster (:mod:`~diffmas.sweep.cluster`,
:mod:`~diffmas.sweep.task`), resuming (:mod:`~diffmas.sweep.resume`), the tables
(:mod:`~diffmas.sweep.table`, :mod:`~diffmas.sweep.runs_table`), plots and progress, the
whole study (:mod:`~diffmas.sweep.study`), and the model-sensitivity study
(:mod:`~diffmas.sweep.sensitivity`).

May import :mod:`diffmas.execute`, :mod:`diffmas.report`, :mod:`diffmas.run`,
:mod:`diffmas.scenario`, :mod:`diffmas.exits` and the cores; never the command line (a
worker runs a ``diffmas`` command as a process, not an import).
"""
