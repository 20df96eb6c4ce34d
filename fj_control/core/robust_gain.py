"""The robust term of the input modification: an L2-gain (H-infinity) design of the s-loop.

With the motor following theta_f, one joint's sliding variable obeys (Eq. 10)

    s' = A s + B1 w + B2 theta_fr,    A = -B_L/J_L,  B1 = B2 = K/J_L,

with the performance output ``z = [H s; D theta_fr]`` (so ``H^T D = 0``, Eq. 12). If
P > 0 satisfies the Riccati inequality (13)

    P A + A^T P + gamma^-2 P B1 B1^T P - P B2 (D^T D)^-1 B2^T P + H^T H <= 0,

the robust term ``theta_fr = -(D^T D)^-1 B2^T P s = -k s`` (14) gives an L2 gain from w
to z of at most gamma (Eq. 17, storage ``E = s^T P s``). With ``Q = P^-1`` the inequality
is the LMI solved here, in the corrected form of the paper notes (Eq. 18 has a typo):

    [[A Q + Q A^T - B2 (D^T D)^-1 B2^T,  B1,          Q H^T],
     [B1^T,                              -gamma^2 I,  0    ],
     [H Q,                               0,           -I   ]]  <= 0,   Q > 0,

linear in Q and gamma^2. Imposed at every vertex of a polytope of (A, B1, B2) it is a
robust (quadratic) design. The s-loop pole with ``theta_fr = -k s`` is
``A - B2 k = -(B_L + K k)/J_L``; its magnitude is the bandwidth the robust term gives.

Two facts of the scalar problem used below (derived, not in the paper):

* The feasible Q of one vertex at fixed gamma is an interval whose upper end is
  ``1/P`` of the stabilising Riccati root, so maximising Q reproduces the closed form;
  for a polytope the result is ``P = max_i P_i`` over the vertices.
* With link damping (A < 0) the minimum gamma is ``D|B1|/sqrt(B2^2 + (A D/H)^2)``,
  a little below ``D|B1|/|B2|`` (the A = 0 value), and it is attained.
"""
from __future__ import annotations

import math
import threading
import time
import warnings
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from fj_control.core.params import ControllerParams, JointParams

#: gamma used when ``ControllerParams.gamma`` is 0: this factor times the minimum.
AUTO_GAMMA_FACTOR = 1.5

_Q_FLOOR = 1e-9       # Q >= floor * I in solver units: keeps Q (and so P) invertible
_Q_CEILING = 1e6      # Q <= ceiling * I: bounds Q in directions H does not weight
_INFEASIBLE = ('infeasible', 'infeasible_inaccurate')
_SOLVER_OPTIONS = {
    'CLARABEL': dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, max_iter=200),
    'SCS': dict(eps_abs=1e-9, eps_rel=1e-9, max_iters=200_000),
}


class InfeasibleGammaError(ValueError):
    """gamma is at or below the smallest L2-gain bound the LMI can certify.

    Attributes ``gamma`` (the requested bound) and ``minimum_gamma``.
    """

    def __init__(self, gamma: float, minimum_gamma: float, formula: str, attained: bool = True):
        self.gamma = float(gamma)
        self.minimum_gamma = float(minimum_gamma)
        bound = 'be at least' if attained else 'exceed'
        super().__init__(f'gamma={gamma:g} is infeasible: it must {bound} the minimum '
                         f'{minimum_gamma:.6g} (= {formula})')


class LMISolverError(RuntimeError):
    """The conic solvers failed to return a usable solution of the LMI."""


@dataclass(frozen=True, eq=False)
class RobustGain:
    """Result of the robust-term LMI.

    ``P`` (n x n) and ``Q = P^-1`` from the solver, ``gamma`` the L2-gain bound (the
    minimised one when the LMI minimised it), ``gain = (D^T D)^-1 B2_nom^T P`` (m x n),
    ``residual`` the largest eigenvalue of the Riccati left side (13) over the vertices,
    divided by ``|H^T H|`` (<= 0 up to solver tolerance), and the solver's report.
    """

    P: np.ndarray
    Q: np.ndarray
    gamma: float
    gain: np.ndarray
    minimised: bool
    residual: float
    status: str
    solver: str
    solve_time: float

    @property
    def p(self) -> float:
        """P of a one-state (one-joint) problem."""
        return _scalar(self.P, 'P')

    @property
    def k(self) -> float:
        """Gain k of ``theta_fr = -k s`` of a one-state, one-input problem."""
        return _scalar(self.gain, 'gain')


@dataclass(frozen=True)
class GainAnalysis:
    """L2 gain from w to z of the s-loop under one fixed gain, per vertex.

    ``gains[i]`` is ``inf`` where the closed loop is not stable (``poles[i] >= 0``).
    """

    gains: tuple[float, ...]
    poles: tuple[float, ...]
    worst: float
    worst_vertex: int


def _scalar(value: np.ndarray, label: str) -> float:
    if np.size(value) != 1:
        raise ValueError(f'{label} has shape {np.shape(value)}; the scalar view needs 1 x 1')
    return float(np.asarray(value).reshape(-1)[0])


def _positive(label: str, value: Any) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{label} must be a positive finite number, got {value!r}') from None
    if not (math.isfinite(number) and number > 0):
        raise ValueError(f'{label} must be a positive finite number, got {value!r}')
    return number


def _finite(label: str, value: Any) -> float:
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f'{label} must be finite, got {value!r}')
    return number


def s_dynamics(link_inertia: float, stiffness: float,
               link_damping: float) -> tuple[float, float, float]:
    """Scalar s-dynamics (Eq. 10): ``A = -B_L/J_L``, ``B1 = B2 = K/J_L``.

    Returns ``(A, B1, B2)`` for load inertia ``J_L`` [kg m^2], stiffness ``K`` [N m/rad]
    and link damping ``B_L`` [N m s/rad] (all link side).
    """
    inertia = _positive('link_inertia', link_inertia)
    spring = _positive('stiffness', stiffness)
    damping = _finite('link_damping', link_damping)
    if damping < 0:
        raise ValueError(f'link_damping must be >= 0, got {link_damping!r}')
    return -damping / inertia, spring / inertia, spring / inertia


def joint_vertices(link_inertia: float, stiffness: float, link_damping: float,
                   uncertainty: float) -> tuple[tuple[float, float, float], ...]:
    """The (A, B1, B2) of Eq. 10 at the corners ``J_L (1 -+ u)`` x ``K (1 -+ u)``.

    Order: (J-, K-), (J-, K+), (J+, K-), (J+, K+); one vertex when ``u = 0``.
    """
    u = _finite('uncertainty', uncertainty)
    if not 0 <= u < 1:
        raise ValueError(f'uncertainty must be in [0, 1), got {uncertainty!r}')
    scales = (1.0,) if u == 0 else (1.0 - u, 1.0 + u)
    return tuple(s_dynamics(link_inertia * j, stiffness * k, link_damping)
                 for j in scales for k in scales)


def minimum_gamma(B1: Any, B2: Any, D: float, A: Any = 0.0, H: float = 1.0) -> float:
    """Smallest L2-gain bound of the scalar problem; the max over vertices for arrays.

    The LMI of one vertex is feasible iff ``A^2 + c H^2 >= 0`` and ``sqrt(.) > A`` with
    ``c = B2^2/D^2 - B1^2/gamma^2``. For ``A >= 0`` that needs ``c > 0``:
    ``gamma > D|B1|/|B2|`` (not attained). For ``A < 0`` (link damping) it is
    ``gamma >= D|B1| / sqrt(B2^2 + (A D/H)^2)`` (attained). With the default ``A = 0``
    this is ``D|B1|/|B2|``. Arrays broadcast; the max over their elements is returned,
    a lower bound on the minimum of the polytopic LMI (which ``solve_robust_lmi``
    computes exactly).
    """
    d = _positive('D', D)
    h = _positive('H', H)
    b1, b2, a = np.broadcast_arrays(np.abs(np.asarray(B1, dtype=float)),
                                    np.abs(np.asarray(B2, dtype=float)),
                                    np.asarray(A, dtype=float))
    if np.any(b2 == 0) or not np.all(np.isfinite(b1 + b2 + a)):
        raise ValueError('B2 must be non-zero and B1, B2, A finite')
    damped = np.where(a < 0, (a * d / h) ** 2, 0.0)
    return float(np.max(d * b1 / np.sqrt(b2 ** 2 + damped)))


def _gamma_formula(A: Any) -> tuple[str, bool]:
    if np.all(np.asarray(A) < 0):
        return 'D|B1|/sqrt(B2^2 + (A D/H)^2)', True
    return 'D|B1|/|B2|', False


def riccati_closed_form(A: float, B1: float, B2: float, H: float, D: float,
                        gamma: float) -> float:
    """Stabilising root P of the scalar Riccati equation ``2AP - c P^2 + H^2 = 0``.

    ``c = B2^2/D^2 - B1^2/gamma^2``; the root is ``P = (A + sqrt(A^2 + c H^2))/c``,
    evaluated as ``H^2 / (sqrt(A^2 + c H^2) - A)`` (same value, no cancellation, and
    valid also for ``c <= 0`` when ``A < 0``). It is the smallest P > 0 satisfying (13),
    and the worst-case closed loop ``A - c P = -sqrt(A^2 + c H^2)`` is stable.

    Raises
    ------
    InfeasibleGammaError
        When no P > 0 satisfies (13), naming ``minimum_gamma(B1, B2, D, A, H)``.
    """
    a = _finite('A', A)
    b1 = _finite('B1', B1)
    b2 = _finite('B2', B2)
    h = _positive('H', H)
    d = _positive('D', D)
    g = _positive('gamma', gamma)
    if b2 == 0:
        raise ValueError('B2 must be non-zero (theta_fr must act on s)')
    c = b2 ** 2 / d ** 2 - b1 ** 2 / g ** 2
    disc = a * a + c * h * h
    root = math.sqrt(disc) if disc >= 0 else math.nan
    if not root - a > 0:
        formula, attained = _gamma_formula(a)
        raise InfeasibleGammaError(g, minimum_gamma(b1, b2, d, a, h), formula, attained)
    return h * h / (root - a)


def _matrix(value: Any) -> np.ndarray:
    return np.atleast_2d(np.asarray(value, dtype=float))


def riccati_residual(P: Any, A: Any, B1: Any, B2: Any, H: Any, D: Any, gamma: float) -> Any:
    """Left side of (13): ``PA + A^T P + P B1 B1^T P/gamma^2 - P B2 (D^T D)^-1 B2^T P + H^T H``.

    Numpy only (an oracle independent of the solver). Scalars or matrices; a float is
    returned when P is a scalar.
    """
    p, a, b1, b2, h, d = (_matrix(v) for v in (P, A, B1, B2, H, D))
    g = _positive('gamma', gamma)
    control = b2 @ np.linalg.solve(d.T @ d, b2.T)
    value = p @ a + a.T @ p + p @ b1 @ b1.T @ p / g ** 2 - p @ control @ p + h.T @ h
    return float(value[0, 0]) if np.ndim(P) == 0 else value


# --- the LMI ---------------------------------------------------------------------------

class _CompiledLMI:
    """A DPP-parametrised LMI of one shape, compiled once and re-solved with new data."""

    def __init__(self, n: int, nw: int, nz: int, count: int, minimise: bool):
        import cvxpy as cp   # here, not at the top: the closed forms above need no solver
        self.Q = cp.Variable((n, n), symmetric=True)
        self.g = cp.Variable(nonneg=True) if minimise else cp.Parameter(nonneg=True)
        self.H = cp.Parameter((nz, n))
        self.vertices = []
        eye = np.eye(n)
        constraints = [self.Q >> _Q_FLOOR * eye, self.Q << _Q_CEILING * eye]
        for _ in range(count):
            a = cp.Parameter((n, n))
            r = cp.Parameter((n, n), symmetric=True)
            b1 = cp.Parameter((n, nw))
            aq = a @ self.Q
            qh = self.Q @ self.H.T
            block = cp.bmat([[aq + aq.T - r, b1, qh],
                             [b1.T, -self.g * np.eye(nw), np.zeros((nw, nz))],
                             [qh.T, np.zeros((nz, nw)), -np.eye(nz)]])
            constraints.append(block << 0)
            self.vertices.append((a, r, b1))
        objective = cp.Minimize(self.g) if minimise else cp.Maximize(cp.trace(self.Q))
        self.problem = cp.Problem(objective, constraints)


_COMPILED: dict[tuple[int, int, int, int, bool], _CompiledLMI] = {}
_COMPILED_LOCK = threading.Lock()


def _parse_vertices(vertices: Sequence[Sequence[Any]]) -> list[tuple[np.ndarray, ...]]:
    parsed = []
    for index, vertex in enumerate(vertices):
        if len(vertex) != 3:
            raise ValueError(f'vertex {index} must be (A, B1, B2), got {len(vertex)} items')
        a, b1, b2 = (_matrix(v) for v in vertex)
        n = a.shape[0]
        if a.shape != (n, n) or b1.shape[0] != n or b2.shape[0] != n:
            raise ValueError(f'vertex {index}: A {a.shape}, B1 {b1.shape}, B2 {b2.shape} '
                             'do not fit (A n x n, B1 n x nw, B2 n x m)')
        if not all(np.all(np.isfinite(m)) for m in (a, b1, b2)):
            raise ValueError(f'vertex {index} has non-finite entries')
        parsed.append((a, b1, b2))
    if not parsed:
        raise ValueError('need at least one vertex (A, B1, B2)')
    shapes = {(a.shape, b1.shape, b2.shape) for a, b1, b2 in parsed}
    if len(shapes) > 1:
        raise ValueError(f'vertices differ in shape: {sorted(shapes)}')
    return parsed


def _weights(H: Any, D: Any, n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    if np.ndim(H) == 0:
        _positive('H', H)
    if np.ndim(D) == 0:
        _positive('D', D)
    h, d = _matrix(H), _matrix(D)
    if h.shape[1] != n or d.shape[1] != m:
        raise ValueError(f'H {h.shape} must have {n} columns and D {d.shape} {m} columns')
    if not (np.all(np.isfinite(h)) and np.all(np.isfinite(d))):
        raise ValueError('H and D must be finite')
    if not np.any(h):
        raise ValueError('H must be non-zero')
    if np.linalg.eigvalsh(d.T @ d).min() <= 0:
        raise ValueError('D must have full column rank (D^T D > 0)')
    return h, d


def _solve(compiled: _CompiledLMI, solver: str) -> tuple[str, float]:
    import cvxpy as cp
    options = _SOLVER_OPTIONS.get(solver, {})
    start = time.perf_counter()
    try:
        with warnings.catch_warnings():   # an inaccurate status is handled by the caller
            warnings.simplefilter('ignore', UserWarning)
            compiled.problem.solve(solver=solver, **options)
    except cp.error.SolverError:
        return 'solver_error', time.perf_counter() - start
    return compiled.problem.status, time.perf_counter() - start


def _lmi_gamma_formula(parsed: list[tuple[np.ndarray, ...]], h: np.ndarray,
                       d: np.ndarray) -> str:
    """How the minimum gamma was found, with the closed form where there is one."""
    if h.size == 1 and d.size == 1 and all(v.size == 1 for vertex in parsed for v in vertex):
        a, b1, b2 = (np.array([vertex[i].item() for vertex in parsed]) for i in range(3))
        formula, _ = _gamma_formula(a)
        if len(parsed) == 1:
            return formula
        bound = minimum_gamma(b1, b2, abs(d.item()), a, abs(h.item()))
        return (f'LMI minimum over {len(parsed)} vertices; the largest vertex '
                f'{formula} is {bound:.6g}')
    return f'LMI minimum over {len(parsed)} vertices'


def solve_robust_lmi(vertices: Sequence[Sequence[Any]], H: Any, D: Any,
                     gamma: float | None = None, *,
                     nominal: Sequence[Any] | None = None,
                     solver: str = 'CLARABEL') -> RobustGain:
    """Solve the corrected LMI (18) in ``Q = P^-1`` at every vertex ``(A_i, B1_i, B2_i)``.

    Parameters
    ----------
    vertices : sequence of (A, B1, B2)
        Scalars or matrices (A n x n, B1 n x nw, B2 n x m), all of one shape.
    H, D : scalar or matrix
        Weights of ``z = [H s; D theta_fr]``; ``D^T D > 0``. Scalars must be positive.
    gamma : float, optional
        With a value, the largest Q (max trace) that satisfies the LMI at this gamma: for
        one vertex that is the stabilising Riccati solution (``riccati_closed_form``).
        With None, gamma^2 is minimised and that gamma reported; the P returned then is
        the solver's point on the edge of feasibility (unbounded without damping, and
        only approximately satisfying (13)): use it for gamma, not as a design.
    nominal : (A, B1, B2), optional
        Model whose B2 forms the gain ``(D^T D)^-1 B2^T P``; default the vertex mean.
    solver : str
        cvxpy solver tried first; SCS is the fallback.

    The data are scaled before solving (a congruence with positive scalars, so the LMI
    is unchanged): ``r = max|B2 (D^T D)^-1 B2^T|``, ``b = max|B1|``,
    ``Q = (sqrt(r)/|H|) Q~``, ``gamma^2 = (b^2/r) g~``, rows scaled by 1/sqrt(r) and
    sqrt(r)/b. For the joint problem Q~ and g~ are O(1).

    Raises
    ------
    InfeasibleGammaError
        gamma at or below the minimum, which is computed by the gamma minimisation.
    LMISolverError
        The solvers failed, or the LMI is infeasible for every gamma.
    """
    parsed = _parse_vertices(vertices)
    n, nw, m = parsed[0][0].shape[0], parsed[0][1].shape[1], parsed[0][2].shape[1]
    h, d = _weights(H, D, n, m)
    if gamma is not None:
        gamma = _positive('gamma', gamma)
    if nominal is None:
        b2_nominal = np.mean([b2 for _, _, b2 in parsed], axis=0)
    else:
        b2_nominal = _parse_vertices([nominal])[0][2]
        if b2_nominal.shape != parsed[0][2].shape:
            raise ValueError(f'nominal B2 {b2_nominal.shape} differs from the vertices')
    weight_inv = np.linalg.inv(d.T @ d)
    controls = [b2 @ weight_inv @ b2.T for _, _, b2 in parsed]
    r = max(np.linalg.norm(c, 2) for c in controls)
    if r == 0:
        raise ValueError('B2 is zero at every vertex: theta_fr cannot act on s')
    b = max(np.linalg.norm(b1, 2) for _, b1, _ in parsed) or math.sqrt(r)
    h_norm = np.linalg.norm(h, 2)
    q_unit, g_unit = math.sqrt(r) / h_norm, b * b / r

    key = (n, nw, h.shape[0], len(parsed), gamma is None)
    with _COMPILED_LOCK:
        compiled = _COMPILED.get(key)
        if compiled is None:
            compiled = _COMPILED[key] = _CompiledLMI(*key)
        compiled.H.value = h / h_norm
        for (a, b1, _), control, (pa, pr, pb) in zip(parsed, controls, compiled.vertices):
            pa.value = a / (h_norm * math.sqrt(r))
            pr.value = (control + control.T) / (2 * r)
            pb.value = b1 / b
        if gamma is not None:
            compiled.g.value = gamma ** 2 / g_unit
        status, used, elapsed, q_scaled, g_scaled = 'not solved', solver, 0.0, None, None
        for name in dict.fromkeys((solver, 'SCS')):
            outcome, spent = _solve(compiled, name)
            elapsed += spent
            solved = outcome in ('optimal', 'optimal_inaccurate') and compiled.Q.value is not None
            if solved and (q_scaled is None or outcome == 'optimal'):
                status, used = outcome, name
                q_scaled = np.array(compiled.Q.value)
                g_scaled = float(compiled.g.value)
            elif q_scaled is None:
                status, used = outcome, name
            if outcome in ('optimal', 'infeasible'):
                break

    if status in _INFEASIBLE:
        if gamma is None:
            raise LMISolverError('the LMI is infeasible for every gamma: is (A, B2) '
                                 'stabilisable at every vertex?')
        best = solve_robust_lmi(parsed, h, d, None, solver=solver).gamma
        if gamma <= best * (1 + 1e-6):
            raise InfeasibleGammaError(gamma, best, _lmi_gamma_formula(parsed, h, d))
        raise LMISolverError(f'{used} reported the LMI infeasible at gamma={gamma:g}, '
                             f'above its minimum {best:.6g}')
    if status not in ('optimal', 'optimal_inaccurate') or q_scaled is None:
        raise LMISolverError(f'LMI solvers failed (last: {used}, status {status!r})')
    Q = q_unit * (q_scaled + q_scaled.T) / 2
    if np.linalg.eigvalsh(Q).min() <= 0:
        raise LMISolverError(f'{used} returned a Q that is not positive definite')
    P = np.linalg.inv(Q)
    P = (P + P.T) / 2
    gamma_value = gamma if gamma is not None else math.sqrt(g_unit * g_scaled)
    hth = np.linalg.norm(h.T @ h, 2)
    residual = max(np.linalg.eigvalsh(riccati_residual(P, a, b1, b2, h, d, gamma_value)).max()
                   for a, b1, b2 in parsed) / hth
    return RobustGain(P=P, Q=Q, gamma=float(gamma_value), gain=weight_inv @ b2_nominal.T @ P,
                      minimised=gamma is None, residual=float(residual), status=status,
                      solver=used, solve_time=elapsed)


# --- one joint ---------------------------------------------------------------------------

def robust_design_at(link_inertia: float, stiffness: float, link_damping: float, *,
                     uncertainty: float, weight_h: float, weight_d: float,
                     gamma: float | None) -> RobustGain:
    """The robust gain for load inertia ``J_L`` (absolute) and the nominal ``K``, ``B_L``.

    The LMI holds at the corners ``J_L (1 -+ u)`` x ``K (1 -+ u)`` with ``H = weight_h``,
    ``D = weight_d``; with ``gamma=None`` the gamma is ``AUTO_GAMMA_FACTOR`` times the
    minimum of this LMI. The gain uses the nominal ``B2 = K/J_L``: ``k = B2 P / D^2``.
    """
    vertices = joint_vertices(link_inertia, stiffness, link_damping, uncertainty)
    if gamma is None:
        gamma = AUTO_GAMMA_FACTOR * solve_robust_lmi(vertices, weight_h, weight_d, None).gamma
    nominal = s_dynamics(link_inertia, stiffness, link_damping)
    return solve_robust_lmi(vertices, weight_h, weight_d, gamma, nominal=nominal)


def robust_design(joint: JointParams, inertia_ratio: float, controller: ControllerParams,
                  gamma: float | None = None) -> RobustGain:
    """The robust gain of ``joint`` with load inertia ``inertia_ratio * J_L``.

    The LMI holds at the corners ``J_L in (1 -+ u) ratio J_L``, ``K in (1 -+ u) K``
    (``u = controller.uncertainty``) with ``H = robust_weight_h``, ``D = robust_weight_d``.
    gamma: the argument if given, else ``controller.gamma`` if non-zero, else
    ``AUTO_GAMMA_FACTOR`` times the minimum of this LMI. The gain uses the nominal
    ``B2 = K/(ratio J_L)``: ``k = B2 P / D^2``. The s-loop pole is then
    ``-(B_L + K k)/(ratio J_L)`` (see ``s_loop_bandwidth``).

    Every vertex scales as 1/J_L (``A/B2 = -B_L/K``), so the solution is exactly
    ``P(ratio) = ratio P(1)`` and k does not depend on the inertia ratio.
    """
    ratio = _positive('inertia_ratio', inertia_ratio)
    if gamma is None and controller.gamma > 0:
        gamma = controller.gamma
    return robust_design_at(ratio * joint.link_inertia, joint.stiffness, joint.link_damping,
                            uncertainty=controller.uncertainty,
                            weight_h=controller.robust_weight_h,
                            weight_d=controller.robust_weight_d, gamma=gamma)


def s_loop_pole(A: Any, B2: Any, k: Any) -> Any:
    """Pole ``A - B2 k`` of ``s' = A s + B2 theta_fr`` under ``theta_fr = -k s`` (arrays ok)."""
    return np.asarray(A) - np.asarray(B2) * np.asarray(k)


def s_loop_bandwidth(joint: JointParams, inertia_ratio: Any, k: Any) -> Any:
    """Bandwidth ``(B_L + K k)/(ratio J_L)`` [rad/s] of the s-loop (minus its pole).

    Nominal stiffness; numpy arrays broadcast. Must stay below what the motor loop
    can follow, since Eq. 10 assumes the motor tracks theta_f exactly.
    """
    ratio = np.asarray(inertia_ratio, dtype=float)
    if np.any(~(ratio > 0)):
        raise ValueError(f'inertia_ratio must be positive, got {inertia_ratio!r}')
    value = (joint.link_damping + joint.stiffness * np.asarray(k, dtype=float)) / (
        ratio * joint.link_inertia)
    return float(value) if np.ndim(value) == 0 else value


def fixed_gain_l2(k: float, vertices: Sequence[Sequence[float]], H: float,
                  D: float) -> GainAnalysis:
    """L2 gain from w to z at each scalar vertex for the fixed gain ``theta_fr = -k s``.

    The closed loop ``s' = (A - B2 k) s + B1 w``, ``z = [H; -D k] s`` is first order, so
    its H-infinity norm is the DC gain ``|B1| sqrt(H^2 + D^2 k^2) / |A - B2 k|`` when
    ``A - B2 k < 0`` (``inf`` otherwise). Unlike the vertex gains ``B2_i P/D^2`` the LMI
    certifies, one k is what the controller applies, so this is the gain it achieves.
    """
    gain = _finite('k', k)
    h, d = _positive('H', H), _positive('D', D)
    gains, poles = [], []
    for a, b1, b2 in vertices:
        pole = float(s_loop_pole(float(a), float(b2), gain))
        poles.append(pole)
        gains.append(abs(float(b1)) * math.hypot(h, d * gain) / -pole if pole < 0 else math.inf)
    if not gains:
        raise ValueError('need at least one vertex (A, B1, B2)')
    worst = int(np.argmax(gains))
    return GainAnalysis(gains=tuple(gains), poles=tuple(poles), worst=gains[worst],
                        worst_vertex=worst)
