"""The gain server's schedule cache: a whole :class:`ScheduleSet`, keyed by what built it.

One JSON file per :func:`schedule_set_key`, a SHA-256 of every input of
``ScheduleSet.build(robot)``: per joint, in order, its name and the :func:`design_key` of
its ``robust`` and ``robust_ff`` designs (stiffness, link inertia and damping, inertia
range, H, D, uncertainty, gamma, grid points, and :func:`code_fingerprint`: the source of
the LMI and schedule code and the cvxpy/Clarabel/SCS/numpy/scipy versions), and the
source of ``servo_settings.py`` (which designs, which joints share a solve). A change to
any of them is another key, so a stale file is never read; it is simply not found.

A file is data, not trusted: :meth:`ScheduleSetCache.load` reads at most
``MAX_BYTES``, needs the format, version and key, the robot's joint names in both
tables, each schedule ``matches`` its joint and design, its spline coefficients
``check_spline``, and each grid P equal to the closed form of the LMI
(``P = max_i P_i`` of the vertices' Riccati roots, ``robust_gain.riccati_closed_form``,
solver-free) to ``P_RTOL``, with an ``auto`` gamma within ``GAMMA_RTOL`` above
``AUTO_GAMMA_FACTOR`` times its lower bound ``minimum_gamma``. Anything else: the file is
ignored (the reason is returned) and the caller synthesises. A hit imports neither cvxpy
nor scipy.

Whole set, not per schedule: the gain server solves the LMIs in a fresh process in one
order, so its synthesis is bit-reproducible, and a hit is that synthesis bit for bit. (A
solve's last bits depend on what the process solved before -- cvxpy compiles the
parametrised LMI on the first solve of its shape -- so schedules solved elsewhere may
differ by ~1e-13.)
"""
from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import tempfile
from pathlib import Path

from fj_control.core.params import ControllerParams, JointParams, RobotConfig
from fj_control.core.schedule import GainSchedule, design_key
from fj_control.core.servo_settings import ScheduleSet, ff_controller

FORMAT = 'fj_control.schedule_set_cache'
VERSION = 1
MAX_BYTES = 4 * 1024 * 1024     # a schedule set of 6 joints is ~20 kB
P_RTOL = 1e-6                   # LMI solutions are within ~2e-10 of the closed form
GAMMA_RTOL = 1e-3               # the polytope's minimum is a hair above the vertex bound
DIRECTORY_NAME = 'gain_schedules'


def user_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/fj_control/gain_schedules``, else ``~/.cache/fj_control/...``."""
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join('~', '.cache')
    return Path(base).expanduser() / 'fj_control' / DIRECTORY_NAME


def _source_digest(module: str) -> str:
    return hashlib.sha256(Path(importlib.util.find_spec(module).origin).read_bytes()).hexdigest()


def schedule_set_key(robot: RobotConfig) -> str:
    """SHA-256 (hex) of every input of ``ScheduleSet.build(robot)`` (module docstring)."""
    ff = ff_controller(robot.controller)
    payload = {
        'format': FORMAT, 'version': VERSION,
        'servo_settings': _source_digest('fj_control.core.servo_settings'),
        'joints': [[j.name, design_key(j, robot.controller), design_key(j, ff)]
                   for j in robot.joints],
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def check_schedule(schedule: GainSchedule, joint: JointParams,
                   controller: ControllerParams) -> str:
    """'' if ``schedule`` is the design of ``joint`` with ``controller`` (to the LMI's
    closed form), else why not. Numpy only."""
    from fj_control.core.robust_gain import (AUTO_GAMMA_FACTOR, joint_vertices,
                                             minimum_gamma, riccati_closed_form)
    if not schedule.matches(joint, controller):
        return f'{joint.name}: schedule does not match the configured design'
    h, d, u = controller.robust_weight_h, controller.robust_weight_d, controller.uncertainty
    bound = 0.0
    for ratio, p in zip(schedule.ratios, schedule.p_grid):
        vertices = joint_vertices(ratio * joint.link_inertia, joint.stiffness,
                                  joint.link_damping, u)
        bound = max(bound, *(minimum_gamma(b1, b2, d, a, h) for a, b1, b2 in vertices))
        try:
            exact = max(riccati_closed_form(a, b1, b2, h, d, schedule.gamma)
                        for a, b1, b2 in vertices)
        except ValueError as exc:     # gamma below the minimum: no P exists
            return f'{joint.name}: {exc}'
        if abs(p / exact - 1.0) > P_RTOL:
            return (f'{joint.name}: P {p!r} at inertia ratio {ratio:g} is not the design\'s '
                    f'{exact!r}')
    if schedule.gamma_source == 'auto':
        wanted = AUTO_GAMMA_FACTOR * bound
        if not wanted <= schedule.gamma <= wanted * (1.0 + GAMMA_RTOL):
            return f'{joint.name}: gamma {schedule.gamma!r} is not {AUTO_GAMMA_FACTOR} x ' \
                   f'the minimum ({wanted!r})'
    return ''


def check_schedule_set(schedules: ScheduleSet, robot: RobotConfig) -> str:
    """'' if ``schedules`` holds exactly the robot's joints, each passing
    :func:`check_schedule` for ``robust`` and ``robust_ff``; else the first reason."""
    names = set(robot.names)
    designs = {'robust': robot.controller, 'robust_ff': ff_controller(robot.controller)}
    for kind, controller in designs.items():
        table = getattr(schedules, kind)
        if set(table) != names:
            return f'{kind}: joints {sorted(table)} are not the robot\'s {sorted(names)}'
        for joint in robot.joints:
            reason = check_schedule(table[joint.name], joint, controller)
            if reason:
                return f'{kind} {reason}'
    return ''


class ScheduleSetCache:
    """A directory of schedule sets, one file ``<schedule_set_key>.json`` each."""

    def __init__(self, directory: str | os.PathLike):
        self.directory = Path(directory).expanduser()

    def path(self, robot: RobotConfig) -> Path:
        return self.directory / f'{schedule_set_key(robot)}.json'

    def load(self, robot: RobotConfig) -> tuple[ScheduleSet | None, str]:
        """``(schedules, '')`` on a valid hit, else ``(None, why)``; never raises for a
        bad, foreign, oversized or missing file."""
        key = schedule_set_key(robot)
        path = self.directory / f'{key}.json'
        try:
            with open(path, 'rb') as stream:
                raw = stream.read(MAX_BYTES + 1)
        except FileNotFoundError:
            return None, 'no entry'
        except OSError as exc:
            return None, f'unreadable: {exc}'
        if len(raw) > MAX_BYTES:
            return None, f'larger than {MAX_BYTES} bytes'
        try:
            data = json.loads(raw)
        except (ValueError, RecursionError) as exc:
            return None, f'not JSON: {exc}'
        if not isinstance(data, dict) or data.get('format') != FORMAT \
                or data.get('version') != VERSION:
            return None, 'not a schedule set cache file of this version'
        if data.get('key') != key:
            return None, 'key does not match the file name'
        try:
            schedules = ScheduleSet.from_dict(data.get('schedules'))
        except (ValueError, TypeError, AttributeError) as exc:
            return None, f'bad schedules: {exc}'
        reason = check_schedule_set(schedules, robot)
        return (None, reason) if reason else (schedules, '')

    def save(self, robot: RobotConfig, schedules: ScheduleSet) -> Path:
        """Write atomically (temporary file, rename); OSError if the directory cannot be
        written."""
        key = schedule_set_key(robot)
        self.directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.directory, prefix='.', suffix='.tmp')
        try:
            with os.fdopen(fd, 'w') as stream:
                json.dump({'format': FORMAT, 'version': VERSION, 'key': key,
                           'schedules': schedules.to_dict()}, stream)
            final = self.directory / f'{key}.json'
            os.replace(tmp, final)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return final
