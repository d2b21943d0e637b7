"""world package: the geometry and world models every node shares.

The Voronoi tie rule and the cells it gives (:mod:`diffmas.world.voronoi`), half-plane
clipping and polygonal cells (:mod:`diffmas.world.polygon`), obstacle shapes
(:mod:`diffmas.world.shapes`), the radio channel model (:mod:`diffmas.world.radio_channel`) and the
seeded random streams (:mod:`diffmas.world.seeds`).  Pure numpy/stdlib; it imports nothing
else of the project, so the plant, the agents and the recorder each depend on it and
never on one another.
"""
