"""Gain schedule of the robust term along the load inertia (paper Sec. 3.3, Fig. 6).

The LMI of ``robust_gain`` is solved offline at grid points of the inertia ratio
``rho = J_L / J_L,nominal`` over the joint's ``inertia_range``; between them ``log P`` is
a cubic spline (not-a-knot) in ``log rho``, and the gain follows from the nominal
model at ``rho``: ``k = B2 P / D^2 = K P / (rho J_L D^2)``.

Why this grid and interpolant:

* P(rho) is smooth and close to a power law. For the relative (+-u) uncertainty
  model every vertex of Eq. 10 scales as 1/J_L, so in fact ``P = rho P(1)`` exactly
  and k is constant. A power law is a straight line in log-log coordinates, which a
  spline reproduces exactly; a smooth departure from it (e.g. an absolute rather than
  relative uncertainty, or damping that does not scale with J_L) stays small there.
* Geometric spacing is uniform in ``log rho``, the variable interpolated, so the
  relative error is spread evenly over a range that spans a decade (0.2 to 2).

The spline's coefficients travel with the schedule (``to_dict``), so a schedule read back
needs no scipy (whose import is most of a warm start): ``from_dict`` checks that they are
the not-a-knot spline of the grid (:func:`check_spline`) and uses them bit for bit.

Lookups use precomputed spline coefficients (``bisect`` and a Horner step for a float,
``searchsorted`` for arrays), no scipy call. Outside the grid the end values are
held: the pose estimate should not leave the range, and the nearest designed gain is
the safe answer if it does.

Cache: :meth:`GainSchedule.build` first looks in a :class:`ScheduleStore` (a directory of
JSON files, one per design, named by :func:`design_key`: a SHA-256 of every input that
determines the result -- the joint's stiffness, link inertia and damping and inertia
range, the weights H and D, the uncertainty, gamma, the number of points -- and of the
code and solvers that compute it, the source of ``robust_gain.py`` and of this module and
the versions of cvxpy, Clarabel, SCS, numpy and scipy). Any change gives another key, so a
stale entry is never read. The store is opt-in: ``$FJ_SCHEDULE_CACHE`` names its
directory (``user``: ``$XDG_CACHE_HOME/fj_control/schedules``, ``~/.cache/...``); unset,
none. A hit costs a file read and no cvxpy import (``robust_gain`` is imported only to
solve).
Each schedule also carries that fingerprint of code and solvers, and :meth:`matches`
requires it, so a ``cache_file`` written by other code is rebuilt too.
"""
from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import importlib.util
import json
import math
import os
import tempfile
import warnings
from bisect import bisect_right
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from fj_control.core.params import ControllerParams, JointParams, RobotConfig

if TYPE_CHECKING:
    from fj_control.core.robust_gain import RobustGain

FORMAT = 'fj_control.gain_schedule'
VERSION = 1
INTERPOLATION = 'cubic spline (not-a-knot) of log P in log inertia ratio'
GAMMA_SOURCES = ('auto', 'controller', 'explicit')

_DESIGN_FIELDS = ('stiffness', 'link_inertia', 'link_damping', 'weight_h', 'weight_d',
                  'gamma', 'uncertainty')


CACHE_ENV = 'FJ_SCHEDULE_CACHE'
_SOLVER_PACKAGES = ('cvxpy', 'clarabel', 'scs', 'numpy', 'scipy')


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 (hex, 16 digits) of the code and solvers a schedule's numbers come from:
    the source of ``robust_gain.py`` and of this module, and the solver package versions."""
    digest = hashlib.sha256()
    for module in ('fj_control.core.robust_gain', __name__):
        digest.update(Path(importlib.util.find_spec(module).origin).read_bytes())
    for package in _SOLVER_PACKAGES:
        digest.update(f'{package}=={_installed_version(package)};'.encode())
    return digest.hexdigest()[:16]


def _installed_version(package: str) -> str:
    """The installed version of ``package``, without importing it: from the one
    ``<package>-<version>.dist-info`` beside it (a directory listing; ~100x cheaper than
    ``importlib.metadata.version``, which scans every path entry), else from
    ``importlib.metadata``; 'absent' if it is not installed."""
    spec = importlib.util.find_spec(package)
    if spec is None:
        return 'absent'
    if spec.origin:
        site = Path(spec.origin).resolve().parent.parent
        found = list(site.glob(f'{package}-*.dist-info'))
        if len(found) == 1:
            return found[0].name[len(package) + 1:-len('.dist-info')]
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return 'absent'


def design_key(joint: JointParams, controller: ControllerParams, points: int | None = None,
               gamma: float | None = None) -> str:
    """SHA-256 (hex) of every input of ``GainSchedule.build(joint, controller, points,
    gamma)`` and of :func:`code_fingerprint`; the joint's name is not in it (schedules of
    equal joints are equal)."""
    low, high = joint.inertia_range
    payload = {
        'format': FORMAT, 'version': VERSION, 'code': code_fingerprint(),
        'joint': [joint.stiffness, joint.link_inertia, joint.link_damping, low, high],
        'controller': [controller.robust_weight_h, controller.robust_weight_d,
                       controller.uncertainty, controller.gamma, controller.schedule_points],
        'points': points, 'gamma': gamma,
    }
    text = json.dumps(payload, sort_keys=True, allow_nan=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


class ScheduleStore:
    """A directory of built schedules, one JSON file per :func:`design_key`.

    ``load`` returns None for a missing, unreadable or foreign file (never raises);
    ``save`` writes atomically (temporary file, then rename) and only warns if it cannot.
    """

    def __init__(self, directory: str | os.PathLike):
        self.directory = Path(directory).expanduser()

    @classmethod
    def default(cls) -> 'ScheduleStore | None':
        """From ``$FJ_SCHEDULE_CACHE``: a directory, ``user`` for the user cache
        (``$XDG_CACHE_HOME/fj_control/schedules``, else ``~/.cache/...``); unset, empty or
        ``off``: None (no store; opt-in, as LMI solves in two processes agree only to the
        solver's tolerance, ~1e-10 relative, not to the bit)."""
        value = os.environ.get(CACHE_ENV, '').strip()
        if value.lower() in ('', 'off', 'none', '0', 'false'):
            return None
        if value.lower() == 'user':
            base = os.environ.get('XDG_CACHE_HOME') or os.path.join('~', '.cache')
            return cls(Path(base).expanduser() / 'fj_control' / 'schedules')
        return cls(value)

    def path(self, key: str) -> Path:
        return self.directory / f'{key}.json'

    def load(self, key: str) -> dict | None:
        try:
            data = json.loads(self.path(key).read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(data, dict) or data.get('key') != key:
            return None
        return data.get('schedule')

    def save(self, key: str, schedule: dict) -> None:
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.directory, suffix='.tmp')
            with os.fdopen(fd, 'w') as stream:
                json.dump({'key': key, 'schedule': schedule}, stream)
            os.replace(tmp, self.path(key))
        except OSError as exc:
            warnings.warn(f'gain schedule cache {self.directory} not written: {exc}',
                          RuntimeWarning, stacklevel=3)


def check_spline(x: np.ndarray, y: np.ndarray, c: np.ndarray, tol: float = 1e-9) -> str:
    """'' if ``c`` (4, n-1) is the not-a-knot cubic spline through ``(x, y)``, else why not.

    Exact where scipy's is exact (``c[3] = y[:-1]``); to ``tol`` (relative to the size of
    y, per power of the shortest interval h for derivatives) the rest: each piece ends at
    the next knot's value, first and second derivatives are continuous, and not-a-knot
    (third derivative continuous at the second and the second-last knot; with 3 knots a
    parabola, with 2 a line). These conditions fix the spline, so coefficients that pass
    give the lookups a fresh ``CubicSpline`` would, to rounding.
    """
    n = x.size
    if c.shape != (4, max(n - 1, 1)) or not np.all(np.isfinite(c)):
        return f'spline coefficients must be a finite (4, {max(n - 1, 1)}) array, got {c.shape}'
    if n == 1:
        return '' if np.array_equal(c[:, 0], [0.0, 0.0, 0.0, y[0]]) else 'bad constant spline'
    if not np.array_equal(c[3], y[:-1]):
        return 'spline does not start each piece at its knot value'
    h = np.diff(x)
    scale = 1.0 + float(np.max(np.abs(y)))
    hmin = float(np.min(h))
    end = ((c[0] * h + c[1]) * h + c[2]) * h + c[3]
    slope = (3 * c[0] * h + 2 * c[1]) * h + c[2]
    curve = 6 * c[0] * h + 2 * c[1]
    bad = [np.max(np.abs(end - y[1:])) > tol * scale,
           n > 2 and np.max(np.abs(slope[:-1] - c[2, 1:])) > tol * scale / hmin,
           n > 2 and np.max(np.abs(curve[:-1] - 2 * c[1, 1:])) > tol * scale / hmin ** 2]
    third = tol * scale / hmin ** 3
    if n == 2:
        bad.append(np.max(np.abs(c[:2])) > third)
    elif n == 3:
        bad.append(np.max(np.abs(c[0])) > third)
    else:
        bad.append(abs(c[0, 0] - c[0, 1]) > third or abs(c[0, -1] - c[0, -2]) > third)
    names = ('end values', 'slopes', 'curvatures', 'not-a-knot condition')
    wrong = [name for name, flag in zip(names, bad) if flag]
    return f'spline is not the not-a-knot spline of the grid ({", ".join(wrong)})' if wrong else ''


def _same(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0)


class GainSchedule:
    """Robust gain k(rho) and P(rho) of one joint over its inertia range.

    Build with ``GainSchedule.build(joint, controller)`` (solves the LMIs) or restore
    with ``from_dict`` (no solving). ``ratios`` and ``p_grid`` are the LMI grid; the
    design inputs (nominal ``stiffness``, ``link_inertia``, ``link_damping``, weights
    ``weight_h`` = H and ``weight_d`` = D, ``gamma``, ``uncertainty``) are kept so the
    schedule can be checked against the exact LMI and against a changed configuration.
    """

    def __init__(self, *, joint_name: str, stiffness: float, link_inertia: float,
                 link_damping: float, weight_h: float, weight_d: float, gamma: float,
                 uncertainty: float, ratios: Any, p_grid: Any, gamma_source: str = 'explicit',
                 fingerprint: str | None = None, spline: Any = None):
        self.joint_name = str(joint_name)
        #: code and solvers the numbers came from (:func:`code_fingerprint`; None: unknown)
        self.fingerprint = fingerprint
        for label, value in (('stiffness', stiffness), ('link_inertia', link_inertia),
                             ('weight_h', weight_h), ('weight_d', weight_d), ('gamma', gamma)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'schedule {joint_name!r}: {label} must be positive, '
                                 f'got {value!r}')
        if not (math.isfinite(link_damping) and link_damping >= 0):
            raise ValueError(f'schedule {joint_name!r}: link_damping must be >= 0')
        if not 0 <= uncertainty < 1:
            raise ValueError(f'schedule {joint_name!r}: uncertainty must be in [0, 1)')
        if gamma_source not in GAMMA_SOURCES:
            raise ValueError(f'gamma_source must be one of {GAMMA_SOURCES}, got {gamma_source!r}')
        r = np.asarray(ratios, dtype=float).reshape(-1)
        p = np.asarray(p_grid, dtype=float).reshape(-1)
        if r.size == 0 or r.shape != p.shape:
            raise ValueError(f'schedule {joint_name!r}: need equally many ratios and P values '
                             f'(at least one), got {r.size} and {p.size}')
        if not (np.all(np.isfinite(r)) and np.all(r > 0) and np.all(np.diff(r) > 0)):
            raise ValueError(f'schedule {joint_name!r}: ratios must be positive and increasing')
        if not (np.all(np.isfinite(p)) and np.all(p > 0)):
            raise ValueError(f'schedule {joint_name!r}: P values must be positive and finite')
        self.stiffness, self.link_inertia = float(stiffness), float(link_inertia)
        self.link_damping, self.uncertainty = float(link_damping), float(uncertainty)
        self.weight_h, self.weight_d, self.gamma = float(weight_h), float(weight_d), float(gamma)
        self.gamma_source = gamma_source
        self.ratios = tuple(float(v) for v in r)
        self.p_grid = tuple(float(v) for v in p)

        x, y = np.log(r), np.log(p)
        if spline is not None:
            coefficients = np.array(spline, dtype=float)
            reason = check_spline(x, y, coefficients)
            if reason:
                raise ValueError(f'schedule {joint_name!r}: {reason}')
        elif r.size == 1:
            coefficients = np.array([[0.0], [0.0], [0.0], [y[0]]])
        else:
            from scipy.interpolate import CubicSpline   # only to build: ~1 s of import
            coefficients = CubicSpline(x, y, bc_type='not-a-knot').c  # (4, n-1), t^3..t^0
        self._knots = [float(v) for v in x]
        self._knot_array = x
        self._coefficients = [tuple(float(v) for v in column) for column in coefficients.T]
        self._coefficient_array = np.array(coefficients)
        self._last = coefficients.shape[1] - 1
        self._low, self._high = self.ratios[0], self.ratios[-1]
        self._k_per_p = self.stiffness / (self.link_inertia * self.weight_d ** 2)

    # --- construction -------------------------------------------------------------------

    @classmethod
    def build(cls, joint: JointParams, controller: ControllerParams, points: int | None = None,
              gamma: float | None = None, store: 'ScheduleStore | None | str' = 'default'
              ) -> 'GainSchedule':
        """Solve the LMI at ``points`` (default ``controller.schedule_points``) ratios.

        The ratios are geometric over ``joint.inertia_range`` (one point if the range is
        a single value). One gamma serves the whole range: ``gamma`` if given, else
        ``controller.gamma`` if non-zero, else ``AUTO_GAMMA_FACTOR`` times the largest
        LMI minimum over the grid.

        ``store`` (default :meth:`ScheduleStore.default`; None: no cache) is read first
        and written after a solve, under :func:`design_key`.
        """
        if store == 'default':
            store = ScheduleStore.default()
        key = design_key(joint, controller, points, gamma) if store is not None else ''
        if store is not None:
            data = store.load(key)
            if data is not None:
                try:
                    found = cls.from_dict(dict(data, joint=joint.name))
                except ValueError:
                    found = None
                if found is not None and found.fingerprint == code_fingerprint():
                    return found
        built = cls._solve(joint, controller, points, gamma)
        if store is not None:
            store.save(key, built.to_dict())
        return built

    @classmethod
    def _solve(cls, joint: JointParams, controller: ControllerParams, points: int | None,
               gamma: float | None) -> 'GainSchedule':
        from fj_control.core.robust_gain import (AUTO_GAMMA_FACTOR, joint_vertices,
                                                 robust_design_at, solve_robust_lmi)
        count = controller.schedule_points if points is None else points
        if not (isinstance(count, (int, np.integer)) and count >= 2):
            raise ValueError(f'points must be an integer >= 2, got {count!r}')
        low, high = joint.inertia_range
        ratios = np.geomspace(low, high, int(count)) if high > low else np.array([low])
        h, d, u = controller.robust_weight_h, controller.robust_weight_d, controller.uncertainty
        if gamma is not None:
            source = 'explicit'
        elif controller.gamma > 0:
            gamma, source = controller.gamma, 'controller'
        else:
            source = 'auto'
            gamma = AUTO_GAMMA_FACTOR * max(
                solve_robust_lmi(joint_vertices(rho * joint.link_inertia, joint.stiffness,
                                                joint.link_damping, u), h, d, None).gamma
                for rho in ratios)
        p_grid = [robust_design_at(rho * joint.link_inertia, joint.stiffness,
                                   joint.link_damping, uncertainty=u, weight_h=h, weight_d=d,
                                   gamma=gamma).p for rho in ratios]
        return cls(joint_name=joint.name, stiffness=joint.stiffness,
                   link_inertia=joint.link_inertia, link_damping=joint.link_damping,
                   weight_h=h, weight_d=d, gamma=gamma, uncertainty=u, ratios=ratios,
                   p_grid=p_grid, gamma_source=source, fingerprint=code_fingerprint())

    # --- lookup -------------------------------------------------------------------------

    @property
    def inertia_range(self) -> tuple[float, float]:
        """First and last grid ratio (the joint's inertia range)."""
        return self._low, self._high

    def _scalar(self, ratio: float) -> tuple[float, float]:
        if not ratio > 0:
            raise ValueError(f'inertia ratio must be positive, got {ratio!r}')
        rho = self._low if ratio < self._low else self._high if ratio > self._high else ratio
        x = math.log(rho)
        i = bisect_right(self._knots, x) - 1
        i = 0 if i < 0 else self._last if i > self._last else i
        c3, c2, c1, c0 = self._coefficients[i]
        t = x - self._knots[i]
        return math.exp(((c3 * t + c2) * t + c1) * t + c0), rho

    def _array(self, ratio: Any) -> tuple[np.ndarray, np.ndarray]:
        rho = np.asarray(ratio, dtype=float)
        if np.any(~(rho > 0)):
            raise ValueError('inertia ratios must be positive')
        rho = np.clip(rho, self._low, self._high)
        x = np.log(rho)
        i = np.clip(np.searchsorted(self._knot_array, x, side='right') - 1, 0, self._last)
        c = self._coefficient_array[:, i]
        t = x - self._knot_array[i]
        return np.exp(((c[0] * t + c[1]) * t + c[2]) * t + c[3]), rho

    def P(self, ratio: Any) -> Any:  # noqa: N802 -- the paper's symbol
        """Scheduled P at inertia ratio(s) ``ratio``; a float for a float."""
        if isinstance(ratio, (int, float)):
            return self._scalar(ratio)[0]
        return self._array(ratio)[0]

    def gain(self, ratio: Any) -> Any:
        """Scheduled k = K P / (rho J_L D^2) of ``theta_fr = -k s``; a float for a float."""
        if isinstance(ratio, (int, float)):
            p, rho = self._scalar(ratio)
            return p * self._k_per_p / rho
        p, rho = self._array(ratio)
        return p * self._k_per_p / rho

    @property
    def k_grid(self) -> tuple[float, ...]:
        """k at the grid ratios."""
        return tuple(p * self._k_per_p / rho for p, rho in zip(self.p_grid, self.ratios))

    # --- checks -------------------------------------------------------------------------

    def exact(self, ratio: float) -> RobustGain:
        """The LMI solved at ``ratio`` with this schedule's design (and gamma)."""
        from fj_control.core.robust_gain import robust_design_at
        return robust_design_at(ratio * self.link_inertia, self.stiffness, self.link_damping,
                                uncertainty=self.uncertainty, weight_h=self.weight_h,
                                weight_d=self.weight_d, gamma=self.gamma)

    def max_relative_error(self, fine_points: int = 200) -> tuple[float, float]:
        """Largest ``|k_schedule / k_LMI - 1|`` over a geometric grid, and its ratio."""
        if not (isinstance(fine_points, (int, np.integer)) and fine_points >= 1):
            raise ValueError(f'fine_points must be a positive integer, got {fine_points!r}')
        ratios = np.geomspace(self._low, self._high, int(fine_points))
        exact = np.array([self.exact(rho).k for rho in ratios])
        error = np.abs(self.gain(ratios) / exact - 1.0)
        worst = int(np.argmax(error))
        return float(error[worst]), float(ratios[worst])

    def matches(self, joint: JointParams, controller: ControllerParams) -> bool:
        """Whether ``build(joint, controller)`` would give this schedule (cache check).

        An ``'explicit'`` gamma matches only a controller that sets the same gamma; a
        schedule from other code or solvers (another :func:`code_fingerprint`) none.
        """
        if self.fingerprint != code_fingerprint():
            return False
        low, high = joint.inertia_range
        points = controller.schedule_points if high > low else 1
        wanted = dict(stiffness=joint.stiffness, link_inertia=joint.link_inertia,
                      link_damping=joint.link_damping, weight_h=controller.robust_weight_h,
                      weight_d=controller.robust_weight_d, uncertainty=controller.uncertainty)
        if controller.gamma > 0:
            gamma_ok = self.gamma_source != 'auto' and _same(self.gamma, controller.gamma)
        else:
            gamma_ok = self.gamma_source == 'auto'
        return (gamma_ok and joint.name == self.joint_name and len(self.ratios) == points
                and _same(self._low, low) and _same(self._high, high)
                and all(_same(getattr(self, key), value) for key, value in wanted.items()))

    # --- cache --------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping; ``from_dict`` restores an identical schedule.

        ``k`` is included for readers of the file; ``from_dict`` recomputes it. ``spline``
        is the (4, n-1) coefficient array (t^3..t^0 per interval of log rho)."""
        return {
            'format': FORMAT,
            'version': VERSION,
            'joint': self.joint_name,
            'design': {key: getattr(self, key) for key in _DESIGN_FIELDS}
            | {'gamma_source': self.gamma_source},
            'interpolation': INTERPOLATION,
            'ratios': list(self.ratios),
            'P': list(self.p_grid),
            'k': list(self.k_grid),
            'spline': self._coefficient_array.tolist(),
            'fingerprint': self.fingerprint,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> 'GainSchedule':
        """Restore a schedule written by ``to_dict``; a wrong format or version is an error."""
        if not isinstance(data, Mapping) or data.get('format') != FORMAT:
            raise ValueError(f'not a gain schedule (format must be {FORMAT!r})')
        if data.get('version') != VERSION:
            raise ValueError(f'gain schedule version {data.get("version")!r} is not {VERSION}')
        try:
            design = data['design']
            values = {key: float(design[key]) for key in _DESIGN_FIELDS}
            fingerprint = data.get('fingerprint')
            return cls(joint_name=data['joint'], ratios=data['ratios'], p_grid=data['P'],
                       gamma_source=design['gamma_source'], spline=data.get('spline'),
                       fingerprint=None if fingerprint is None else str(fingerprint), **values)
        except (KeyError, TypeError) as exc:
            raise ValueError(f'gain schedule is missing or has a bad field: {exc}') from exc

    def __repr__(self) -> str:
        return (f'GainSchedule({self.joint_name!r}, ratios {self._low:g}..{self._high:g} '
                f'({len(self.ratios)} points), H={self.weight_h:g}, D={self.weight_d:g}, '
                f'gamma={self.gamma:g})')


def build_schedules(robot: RobotConfig, points: int | None = None) -> dict[str, GainSchedule]:
    """One schedule per joint of ``robot`` with its controller design, in joint order."""
    return {joint.name: GainSchedule.build(joint, robot.controller, points)
            for joint in robot.joints}
