"""Perception of the simulated world: the ray-cast oracle (:mod:`sim.perception.oracle`) and
perception from depth and colour images (:mod:`sim.perception.depth`, with its sensor model,
tracker and the :class:`~sim.perception.bodies.DepthSimWorld` that acts on perceived names)."""
