"""One run of a scenario: from the validated scenario to the nodes' parameters
(:mod:`~diffmas.runs.assembly`), the processes (:mod:`~diffmas.runs.launcher`,
:mod:`~diffmas.runs.procs`, :mod:`~diffmas.runs.nodes`), the whole loop in one process
(:mod:`~diffmas.runs.inprocess`), what the launcher collects and says
(:mod:`~diffmas.runs.collector`, :mod:`~diffmas.runs.watch`), the validated run request
(:mod:`~diffmas.runs.request`) and the obstacle-free twin (:mod:`~diffmas.runs.twin`).

May import :mod:`diffmas.scenario`, :mod:`diffmas.exits` and the cores (bus, plant,
agents, recorder, view, world); never a report, a sweep or the command line.
"""
