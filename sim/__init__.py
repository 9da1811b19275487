"""Physics backends, scenes, perception and execution for the Panda world."""
