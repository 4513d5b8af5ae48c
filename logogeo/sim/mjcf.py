"""The MJCF writer of a generated scene: :attr:`logogeo.sim.scene.Scene.mjcf` is ``scene_mjcf(scene)``.

The text is a pure function of the scene: every number is written with at most
:data:`~logogeo.sim.scene_types.DECIMALS` decimals (:func:`fmt`), so the same scene gives byte-identical MJCF.
The robot body goes where the ``<!-- robot -->`` comment stands (:func:`logogeo.sim.world.robot_mjcf`).
"""

from __future__ import annotations

import math
from typing import Any

from logogeo.sim.scene_types import DECIMALS, rounded

__all__ = ["scene_mjcf", "fmt"]


def _num(x: float) -> str:
    s = f"{rounded(x):.{DECIMALS}f}".rstrip("0").rstrip(".")
    return "0" if s in ("", "-0") else s


def fmt(*xs: float) -> str:
    """The numbers as MJCF attribute text: space-separated, trailing zeros dropped."""
    return " ".join(_num(x) for x in xs)


def scene_mjcf(scene: Any) -> str:
    """The MJCF text of a :class:`logogeo.sim.scene.Scene` (environment only; the robot is added by the world)."""
    f = fmt
    x0, y0, x1, y1 = scene.bounds
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    out: list[str] = []
    w = out.append
    w(f'<mujoco model="logogeo_{scene.family}_{scene.seed}">')
    w('  <compiler angle="radian" autolimits="true"/>')
    w('  <option timestep="0.1" gravity="0 0 0"/>')
    w(f'  <statistic extent="1" center="{f(cx, cy, 1.0)}"/>')
    w("  <visual>")
    w('    <global offwidth="640" offheight="480"/>')
    w('    <quality offsamples="0" shadowsize="0"/>')
    w('    <map znear="0.05" zfar="50"/>')
    w('    <headlight ambient="0.35 0.35 0.35" diffuse="0.35 0.35 0.35" specular="0 0 0"/>')
    w("  </visual>")
    w("  <asset>")
    for i, t in enumerate(scene.textures):
        mark = f' mark="{t.mark}" random="{f(t.random)}" markrgb="{f(*t.markrgb)}"' if t.mark != "none" else ""
        w(f'    <texture name="tex{i}" type="2d" builtin="{t.builtin}" rgb1="{f(*t.rgb1)}" rgb2="{f(*t.rgb2)}"'
          f' width="{t.size}" height="{t.size}"{mark}/>')
    for i, m in enumerate(scene.materials):
        w(f'    <material name="mat{i}" texture="tex{m.texture}" texuniform="false" texrepeat="{f(*m.texrepeat)}"'
          f' rgba="{f(*m.rgba)}" specular="0" shininess="0" reflectance="0"/>')
    w("  </asset>")
    w("  <worldbody>")
    for k, (p, d) in enumerate(scene.lights):
        w(f'    <light name="light{k}" type="directional" pos="{f(*p)}" dir="{f(*d)}" castshadow="false"'
          f' diffuse="0.35 0.35 0.35" specular="0 0 0"/>')
    sx, sy = (x1 - x0) / 2 + 1.0, (y1 - y0) / 2 + 1.0
    nm = len(scene.materials)
    w(f'    <geom name="floor" type="plane" pos="{f(cx, cy, 0.0)}" size="{f(sx, sy, 2.0)}" material="mat{nm - 2}"'
      f' contype="0" conaffinity="0"/>')
    w(f'    <geom name="ceiling" type="plane" pos="{f(cx, cy, scene.height)}" euler="{f(math.pi, 0.0, 0.0)}"'
      f' size="{f(sx, sy, 2.0)}" material="mat{nm - 1}" contype="0" conaffinity="0"/>')
    for i, p in enumerate(scene.primitives):
        solid = p.role != "lintel"
        col = 'contype="0" conaffinity="1"' if solid else 'contype="0" conaffinity="0"'
        yaw = f' euler="0 0 {f(p.yaw)}"' if p.yaw != 0.0 else ""
        w(f'    <geom name="{p.role}{i}" type="{p.kind}" pos="{f(*p.pos)}" size="{f(*p.size)}"{yaw}'
          f' material="mat{p.material}" {col}/>')
    w("    <!-- robot -->")
    w("  </worldbody>")
    w("</mujoco>")
    return "\n".join(out) + "\n"
