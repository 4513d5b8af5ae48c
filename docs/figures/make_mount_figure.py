"""Draw docs/figures/mount.png: the chassis and camera frames of a yaw-free mount (side view).

The camera axes are read off ``CameraMount.T_base_cam`` itself, so the figure shows what the
code does. Run: ``.venv/bin/python docs/figures/make_mount_figure.py``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from logogeo import CameraMount


def main() -> None:
    mount = CameraMount(height=0.9, pitch=np.deg2rad(20.0), forward=0.1)
    M = mount.T_base_cam.as_matrix()
    centre = M[:3, 3]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.axhline(0.0, color="0.4", lw=1)
    ax.fill_between([-0.6, 1.9], -0.08, 0.0, color="0.85")
    ax.add_patch(plt.Rectangle((-0.25, 0.0), 0.5, 0.55, fc="#cfe0f3", ec="#3a6ea5"))
    ax.plot([0.0, centre[0]], [0.55, centre[2]], color="0.6", lw=2)
    L = 0.35
    # chassis frame (side view: x forward to the right, z up; y points out of the page)
    ax.annotate("", (L, 0), (0, 0), arrowprops=dict(arrowstyle="->", color="k", lw=2))
    ax.annotate("", (0, L), (0, 0), arrowprops=dict(arrowstyle="->", color="k", lw=2))
    ax.text(L + 0.02, -0.05, "$x_{base}$ forward")
    ax.text(-0.2, L + 0.03, "$z_{base}$ up")
    ax.text(-0.05, -0.12, "base origin (ground, y left = out of page)", fontsize=8)
    # camera frame: columns of R_base_cam, projected on the x-z plane
    for col, name, colour in ((2, "$z_{cam}$ optical axis", "tab:blue"), (1, "$y_{cam}$ down", "tab:green")):
        d = M[:3, col] * L
        ax.annotate("", (centre[0] + d[0], centre[2] + d[2]), (centre[0], centre[2]),
                    arrowprops=dict(arrowstyle="->", color=colour, lw=2))
        ax.text(centre[0] + d[0] + 0.02, centre[2] + d[2], name, color=colour)
    ax.plot(*centre[[0, 2]], "o", color="tab:red")
    ax.text(centre[0] - 0.05, centre[2] + 0.07, "$x_{cam}$ right = into page", color="tab:red", fontsize=8)
    ax.plot([centre[0], centre[0] + 1.6], [centre[2], centre[2]], ":", color="0.5")
    a = np.linspace(0, -mount.pitch, 20)
    ax.plot(centre[0] + 0.8 * np.cos(a), centre[2] + 0.8 * np.sin(a), color="tab:orange")
    ax.text(centre[0] + 0.82, centre[2] - 0.17, r"pitch $\varphi$ (down > 0)", color="tab:orange")
    ax.annotate("", (centre[0] + 0.05, centre[2]), (centre[0] + 0.05, 0),
                arrowprops=dict(arrowstyle="<->", color="0.3"))
    ax.text(centre[0] + 0.08, centre[2] / 2, "height h")
    ax.text(0.55, 1.25, r"$T_{world\_base} = T_{world\_cam} \cdot T_{cam\_base}$", fontsize=11)
    ax.set_xlim(-0.6, 1.9)
    ax.set_ylim(-0.15, 1.4)
    ax.set_aspect("equal")
    ax.axis("off")
    fig.tight_layout()
    out = Path(__file__).with_name("mount.png")
    fig.savefig(out, dpi=130)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
