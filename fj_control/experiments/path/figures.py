"""Figures of the sec. 4.2 path: Fig. 9 (top view), Fig. 10 (far corners), the path error over
time and Fig. 5 (axis-1 inertia against the pose)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:     # run.py imports this module
    from .run import PathRun

def path_figures(out: Path, run: PathRun) -> None:
    """Write ``fig9_path.png`` (top view: reference and each method), ``fig10_corners.png``
    (the two far corners magnified), ``path_error.png`` (path error over time) and
    ``fig5_axis1_inertia.png`` (axis-1 load inertia against the pose)."""
    from ...core.robot_model import plot_axis1_inertia
    from ..figures import _plt
    plot_axis1_inertia(Path(out) / 'fig5_axis1_inertia.png')
    plt = _plt()
    reference = run.path.points(np.linspace(0.0, run.path.length, 4000))

    def draw(ax):
        ax.plot(reference[:, 1], reference[:, 0], 'k-', lw=2.5, label='reference')
        for method, tool in run.tool.items():
            ax.plot(tool[:, 1], tool[:, 0], lw=1.0, label=method)
        ax.set_xlabel('y [m]')
        ax.set_ylabel('x [m] (away from the robot)')
        ax.set_aspect('equal')
        ax.grid(True, alpha=0.3)

    fig, ax = plt.subplots(figsize=(6, 5))
    draw(ax)
    ax.set_title('Tool path, top view (cf. Fig. 9)')
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / 'fig9_path.png', dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    window = 0.4 * run.path.radius
    for ax, corner in zip(axes, run.path.corners[[1, 2]]):   # the far corners (x max)
        nearest = reference[np.argmin(np.linalg.norm(reference - corner, axis=1))]
        draw(ax)
        ax.set_xlim(nearest[1] - window, nearest[1] + window)
        ax.set_ylim(nearest[0] - window, nearest[0] + window)
        ax.set_title(f'corner x={corner[0]:.2f} m, y={corner[1]:+.2f} m (cf. Fig. 10)')
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / 'fig10_corners.png', dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for method, error in run.error.items():
        ax.plot(run.logs[method].t, 1e3 * error, label=method)
    ax.axvline(run.ref.duration, color='grey', lw=0.5)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('path error [mm]')
    ax.set_title('Distance of the tool point to the reference path')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / 'path_error.png', dpi=120)
    plt.close(fig)
