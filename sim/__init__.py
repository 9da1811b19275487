"""Physics backends, scenes, perception and execution for the Panda world."""

import os

# MuJoCo picks its GL platform when it is first imported; offscreen EGL works here.
os.environ.setdefault("MUJOCO_GL", "egl")
