"""Physics engines behind one interface (see :mod:`backends.base`). Never imports dr_bench."""

import ctypes.util
import os
import sys

# MuJoCo picks its OpenGL backend from MUJOCO_GL when it is first imported; its default (GLFW) needs a
# display. On a Linux machine without one, EGL draws offscreen (dm_control's and MuJoCo's rendering
# docs: MUJOCO_GL=egl for headless rendering). Only where libEGL is installed: a GL backend whose
# library is missing makes `import mujoco` itself fail. A MUJOCO_GL the user set is kept.
if (sys.platform.startswith("linux") and "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY")
        and not os.environ.get("WAYLAND_DISPLAY") and ctypes.util.find_library("EGL")):
    os.environ["MUJOCO_GL"] = "egl"

from backends.base import HOPPER_ASSET, PhysicalParameters, PhysicsBackend  # noqa: E402
from backends.registry import BACKENDS, backend_class, make_backend  # noqa: E402

__all__ = ["BACKENDS", "HOPPER_ASSET", "PhysicalParameters", "PhysicsBackend", "backend_class", "make_backend"]
