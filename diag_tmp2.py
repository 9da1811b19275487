import dataclasses
from boxels.scene import ObjectSpec
from sim import scenes
from planning.task.planner import TaskPlanner
import planning.task.planner as P
print([n for n in dir(P) if not n.startswith("_")])
