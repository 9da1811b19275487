"""Test set-up: offscreen MuJoCo rendering before anything imports mujoco.

MuJoCo picks its GL platform when it is first imported; without a display the
default (GLFW) aborts the process at the first render, so the tests ask for
EGL unless the caller chose a platform.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
