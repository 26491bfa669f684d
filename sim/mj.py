"""MuJoCo, imported with a headless OpenGL default: every module that uses MuJoCo imports it from here,

    from .mj import mujoco          # not `import mujoco`

MuJoCo picks its OpenGL backend from MUJOCO_GL once, when it is first imported; without it, on Linux,
it picks GLFW, which needs a display. Importing `mujoco` through this module sets MUJOCO_GL=egl first
unless the environment already names a backend (osmesa, glfw, ...), which is kept. A plain
`import mujoco` sorted ahead of the project's imports (ruff's import order puts third-party first)
cannot then slip in before the default.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

__all__ = ["mujoco"]
