"""The sense-plan-act agent (thesis Algorithm 2) and the world protocols it needs."""
