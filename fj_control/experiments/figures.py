"""PNG figures of the experiments, in the spirit of the paper's Figs 6-8 (matplotlib, Agg)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def robust_gain_figure(path: Path, gains) -> None:
    """Fig. 6: robust gain P against load inertia, exact LMI at points and the schedule."""
    plt = _plt()
    lo, hi = gains.joint.inertia_range
    fine = np.geomspace(lo, hi, 60)
    coarse = np.geomspace(lo, hi, 12)
    from ..core.robust_gain import robust_design
    exact = [robust_design(gains.joint, float(r), gains.controller).p for r in coarse]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(coarse, exact, 'o', label='LMI (exact)')
    ax.plot(fine, gains.schedule.P(fine), '-', label='schedule')
    ax.set_xlabel('load inertia / nominal')
    ax.set_ylabel('robust gain P')
    ax.set_title('Axis 1 robust gain over the load inertia (cf. Fig. 6)')
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def tracking_figure(path: Path, ref, series: dict[str, np.ndarray], title: str) -> None:
    """Figs 7-8: reference and link angle, and the tracking error, for several methods."""
    plt = _plt()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax1.plot(ref.t, np.degrees(ref.position), 'k--', label='reference')
    for name, link in series.items():
        ax1.plot(ref.t, np.degrees(link), label=name)
        ax2.plot(ref.t, np.degrees(ref.position - link), label=name)
    ax1.set_ylabel('axis-1 angle [deg]')
    ax1.set_title(title)
    ax1.legend(fontsize=8)
    ax2.set_ylabel('error [deg]')
    ax2.set_xlabel('time [s]')
    ax2.axhline(0.01, color='grey', lw=0.5)
    ax2.axhline(-0.01, color='grey', lw=0.5)
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    ax2.set_xlim(0, min(ref.t[-1], 1.2))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


FIGURE_METHODS = ('conventional', 'robust', 'robust_ff', 'ppi_ff', 'shaper_zv')


def joint_step_figures(out: Path, ref, cases, link, torque, gains, ideal) -> None:
    """Write fig6 (gain schedule) and one tracking figure per pose (nominal plant)."""
    robust_gain_figure(out / 'fig6_robust_gain.png', gains)
    poses = sorted({c.inertia_ratio for c in cases})
    for ratio in poses:
        series = {}
        for i, c in enumerate(cases):
            if (c.inertia_ratio == ratio and c.inertia_error == 0 and c.stiffness_error == 0
                    and c.method in FIGURE_METHODS):
                series[c.method] = link[:, i]
        for c, run in ideal.items():
            if c.inertia_ratio == ratio:
                series['robust, ideal motor loop'] = run
        name = f'tracking_J{ratio:g}x.png'
        tracking_figure(out / name, ref, series,
                        f'Axis 1, 0 -> -10 deg, load inertia {ratio:g} x nominal (cf. Figs 7-8)')
    _summary_figure(out / 'delay_settling.png', cases, link, torque, ref)


def _summary_figure(path: Path, cases, link, torque, ref) -> None:
    from ..core.metrics import servo_delay_50, settling_time
    plt = _plt()
    methods = [m for m in dict.fromkeys(c.method for c in cases) if m in FIGURE_METHODS]
    poses = sorted({c.inertia_ratio for c in cases})
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    width = 0.8 / len(methods)
    for j, m in enumerate(methods):
        d, s = [], []
        for ratio in poses:
            i = next(i for i, c in enumerate(cases) if c.method == m and c.inertia_ratio == ratio
                     and c.inertia_error == 0 and c.stiffness_error == 0)
            d.append(1e3 * servo_delay_50(ref.t, ref.position, link[:, i]))
            st = settling_time(ref.t, ref.position, link[:, i], ref.duration)
            s.append(1e3 * st if math.isfinite(st) else np.nan)
        x = np.arange(len(poses)) + j * width
        ax1.bar(x, d, width, label=m)
        ax2.bar(x, s, width, label=m)
    for ax, label in ((ax1, 'servo delay [ms]'), (ax2, 'settling time (0.01 deg) [ms]')):
        ax.set_xticks(np.arange(len(poses)) + 0.4 - width / 2)
        ax.set_xticklabels([f'{p:g}x' for p in poses])
        ax.set_xlabel('load inertia / nominal (nominal plant)')
        ax.set_ylabel(label)
        ax.grid(True, axis='y', alpha=0.3)
    ax1.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
