"""Task and motion planning over Boxels: belief, PDDL, streams, Fast Downward, agent."""
