"""diffmas: a distributed simulator of mobile actuator robots that neutralise a diffusing
pollutant, guided by centroidal Voronoi tessellations, over Eclipse Zenoh, recorded to MCAP.

One import package. Its rooms (docs/architecture.md, Packages):

- the cores, each a top-level folder of the repository: :mod:`diffmas.world` (geometry),
  :mod:`diffmas.bus` (messages, keys, codec, buses), :mod:`diffmas.plant`,
  :mod:`diffmas.agents`, :mod:`diffmas.recorder`, :mod:`diffmas.view`;
- the application: :mod:`diffmas.scenario` (configuration), :mod:`diffmas.runs` (one run),
  :mod:`diffmas.report` (metrics, plots), :mod:`diffmas.execute` (a run request carried
  out), :mod:`diffmas.sweeps`, :mod:`diffmas.cli` (the verbs), :mod:`diffmas.exits`.
"""
