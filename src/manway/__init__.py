"""manway: safety-critical control of a quadruped with a roller arm inside a distillation column."""

import os

# Offscreen rendering without a display or GPU: EGL (Mesa) unless the user chose a backend.
# MuJoCo reads this when it is first imported, so it is set before any submodule imports it.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
