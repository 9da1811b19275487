"""Perception of the simulated world: today the ray-cast oracle (:mod:`sim.perception.oracle`)."""
