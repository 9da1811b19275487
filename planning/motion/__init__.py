"""Motion: the belief's collision world, grasps, mink IK and OMPL RRT-Connect paths."""
