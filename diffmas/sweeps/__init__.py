"""Sweeps: many scenario runs and one comparison table. The sweep file
(:mod:`~diffmas.sweeps.schema`) and its plan (:mod:`~diffmas.sweeps.plan`), its runs on this
machine (:mod:`~diffmas.sweeps.local`) or on a Dask cluster (:mod:`~diffmas.sweeps.cluster`,
:mod:`~diffmas.sweeps.task`), resuming (:mod:`~diffmas.sweeps.resume`), the tables
(:mod:`~diffmas.sweeps.table`, :mod:`~diffmas.sweeps.runs_table`), plots and progress, the
whole study (:mod:`~diffmas.sweeps.study`), and the model-sensitivity study
(:mod:`~diffmas.sweeps.sensitivity`).

May import :mod:`diffmas.execute`, :mod:`diffmas.report`, :mod:`diffmas.runs`,
:mod:`diffmas.scenario`, :mod:`diffmas.exits` and the cores; never the command line (a
worker runs a ``diffmas`` command as a process, not an import).
"""
