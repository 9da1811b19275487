import numpy as np
from boxels.scene import ObjectSpec
from planning.motion.grasps import sample_grasps
from planning.motion.ik import ArmIK
from planning.motion.kinematics import compute_kin, descent, way_out
ik = ArmIK()
target = ObjectSpec("target", (0.09, 0.05, 0.08), (0.52, 0.08, 0.04), 0.1, role="target")
board = ObjectSpec("board", (0.16, 0.30, 0.02), (0.55, 0.08, 0.16), 0.0, movable=False, role="occluder")
for g in sample_grasps(target, [board]):
    print(g.kind, np.round(g.approach,2), np.round(g.contact,3), g.lift)
    for sol in compute_kin(ik, target, g, None):
        d = descent(ik, sol)
        print("   ", d.ok, d.reason, None if not d.ok else way_out(ik, sol, d.waypoints[-1]) is not None)
print("---")
g = next(sample_grasps(target, [board]))
sol = next(compute_kin(ik, target, g, None))
print(np.round(sol.q,3)); print(np.round(ik.lower,3)); print(np.round(ik.upper,3))
d = descent(ik, sol); print(np.round(d.waypoints,3))
