"""One run of a scenario: from the validated scenario to the nodes' parameters
(:mod:`~diffmas.run.assembly`), the processes (:mod:`~diffmas.run.launcher`,
:mod:`~diffmas.run.procs`, :mod:`~diffmas.run.nodes`), the whole loop in one process
(:mod:`~diffmas.run.inprocess`), what the launcher collects and says
(:mod:`~diffmas.run.collector`, :mod:`~diffmas.run.watch`), the validated run request
(:mod:`~diffmas.run.request`) and the obstacle-free twin (:mod:`~diffmas.run.twin`).

May import :mod:`diffmas.scenario`, :mod:`diffmas.exits` and the cores (bus, plant,
agents, recorder, view, world); never a report, a sweep or the command line.
"""
