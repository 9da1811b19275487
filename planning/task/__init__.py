"""The task planner: PDDL domain and problems, streams, lazy search, Fast Downward."""
