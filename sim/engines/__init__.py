"""Physics engines behind one interface (:mod:`sim.engines.base`), built by name in
:mod:`sim.engines.registry`."""
