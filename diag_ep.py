import dataclasses, json, sys
from boxels.scene import ObjectSpec
from experiments.episodes import EpisodeConfig, run_episode
from sim import scenes
backend = sys.argv[1] if len(sys.argv) > 1 else "mujoco"
base = scenes.generate_scene("holding", 1, 0)
target = ObjectSpec("target", (0.09, 0.05, 0.08), (0.52, 0.08, 0.04), 0.1, role="target")
board = ObjectSpec("board", (0.16, 0.30, 0.02), (0.55, 0.08, 0.16), 0.0, movable=False, role="occluder")
scene = dataclasses.replace(base.with_objects([target, board]), goal={"kind": "holding", "target": "target"})
r = run_episode(EpisodeConfig("holding", 1, 0, backend=backend), scene)
d = r.to_dict() if hasattr(r, "to_dict") else dataclasses.asdict(r)
print(d["success"], d["exit_reason"], d["message"][:300], d["plan"], d["planning_time_s"])
