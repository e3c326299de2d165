import os as _os

# Headless rendering through EGL (Mesa on a CPU) unless the user picked a backend; must be
# set before MuJoCo creates its first GL context.
_os.environ.setdefault("MUJOCO_GL", "egl")
