"""The sec. 4.2 path's geometry: the rounded rectangle (step 1 of ``fj_control.experiments.path``).

Straight sides joined by 90-degree turns whose heading follows the quintic smooth step (continuous
curvature), and the distance of points to the path (the metric of step 6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

CENTRE = (2.1, 0.0, 0.5)      # m: rectangle centre; far corners at 2.38 m of 2.63 m reach

SIZE = (0.5, 0.8)             # m: extent along x (radial) and y (across)

CORNER_RADIUS = 0.1           # m

PATH_STEP = 1e-3              # m: IK / time-scaling grid along the path

_GAUSS = np.polynomial.legendre.leggauss(24)


class PathError(ValueError):
    """A path or trajectory that cannot be built (geometry, IK or limits)."""


def _smooth_step(u):
    return u ** 3 * (10.0 + u * (-15.0 + 6.0 * u))


# --- geometry ------------------------------------------------------------------------------

@dataclass(frozen=True)
class RoundedRectangle:
    """Closed path of arc length ``length`` in the plane ``z = centre[2]``, counter-clockwise
    seen from above, starting and ending at the middle of the side nearest the robot
    (``x = centre[0] - size[0]/2``), heading -y.

    ``size`` is the extent along x and y [m]; ``radius`` the distance of each corner's
    tangent points from the sharp corner (that of a circular arc of this radius). The
    corner is a curvature-continuous turn (see the module docstring).
    """

    centre: tuple[float, float, float] = CENTRE
    size: tuple[float, float] = SIZE
    radius: float = CORNER_RADIUS
    _pieces: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        lx, ly = self.size
        d = self.radius
        if not (d > 0 and lx > 2 * d and ly > 2 * d):
            raise PathError(f'need 0 < radius < size/2, got size {self.size}, radius {d}')
        turn = d / self.corner_shape()    # corner arc length l, with extent d = l * c
        cx, cy, _ = self.centre
        point = np.array([cx - lx / 2, cy])
        heading = -0.5 * math.pi
        pieces = []
        for straight in (ly / 2 - d, lx - 2 * d, ly - 2 * d, lx - 2 * d):
            pieces.append(('line', point.copy(), heading, straight))
            point = point + straight * np.array([math.cos(heading), math.sin(heading)])
            pieces.append(('turn', point.copy(), heading, turn))
            point = point + d * (np.array([math.cos(heading), math.sin(heading)])
                                 + np.array([-math.sin(heading), math.cos(heading)]))
            heading += 0.5 * math.pi
        pieces.append(('line', point.copy(), heading, ly / 2 - d))
        object.__setattr__(self, '_pieces', tuple(pieces))

    @staticmethod
    def corner_shape() -> float:
        """``c = int_0^1 cos((pi/2) S(u)) du``: a turn of arc length l reaches c l along
        each side (0.588)."""
        x, w = _GAUSS
        u = 0.5 * (x + 1.0)
        return float(0.5 * np.sum(w * np.cos(0.5 * math.pi * _smooth_step(u))))

    @property
    def turn_length(self) -> float:
        """Arc length of one corner turn [m]."""
        return self._pieces[1][3]

    @property
    def peak_curvature(self) -> float:
        """Largest curvature of the turns [1/m] (at their middle): (pi/2) 1.875 / l."""
        return 0.5 * math.pi * 1.875 / self.turn_length

    @property
    def length(self) -> float:
        """Total arc length [m]."""
        return float(sum(p[3] for p in self._pieces))

    @property
    def corners(self) -> np.ndarray:
        """The four sharp corners (4, 3) [m] (the turns cut them)."""
        cx, cy, cz = self.centre
        hx, hy = self.size[0] / 2, self.size[1] / 2
        return np.array([[cx - hx, cy - hy, cz], [cx + hx, cy - hy, cz],
                         [cx + hx, cy + hy, cz], [cx - hx, cy + hy, cz]])

    def points(self, s) -> np.ndarray:
        """Tool points (n, 3) [m] at arc lengths ``s`` (clipped to [0, length])."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.length)
        starts = np.cumsum([0.0] + [p[3] for p in self._pieces])
        index = np.clip(np.searchsorted(starts, s, side='right') - 1, 0, len(self._pieces) - 1)
        out = np.empty((len(s), 3))
        out[:, 2] = self.centre[2]
        x, w = _GAUSS
        for i, (kind, start, heading, length) in enumerate(self._pieces):
            mask = index == i
            if not mask.any():
                continue
            sigma = s[mask] - starts[i]
            if kind == 'line':
                out[mask, :2] = start + sigma[:, None] * np.array([math.cos(heading),
                                                                   math.sin(heading)])
            else:       # Gauss-Legendre quadrature of (cos phi, sin phi) over [0, sigma]
                nodes = 0.5 * sigma[:, None] * (x + 1.0)
                phi = heading + 0.5 * math.pi * _smooth_step(nodes / length)
                half = 0.5 * sigma[:, None]
                out[mask, 0] = start[0] + np.sum(half * w * np.cos(phi), axis=1)
                out[mask, 1] = start[1] + np.sum(half * w * np.sin(phi), axis=1)
        return out


class PathDistance:
    """Distance of points to the nearest point of a path, from a dense polyline of it.

    The polyline has vertices every ``spacing`` of arc length; a query takes the two
    nearest vertices (k-d tree) and the distance to the segments next to each (two, not
    one: on a closed path the first and last vertex coincide, and the nearest may be
    either). With 0.2 mm spacing the polyline departs from the curve by
    ``spacing^2 kappa / 8`` < 0.1 um.
    """

    def __init__(self, path: RoundedRectangle, spacing: float = 2e-4):
        count = int(math.ceil(path.length / spacing)) + 1
        self.vertices = path.points(np.linspace(0.0, path.length, count))
        self._tree = cKDTree(self.vertices)

    def __call__(self, points) -> np.ndarray:
        """Distances (n,) [m] of ``points`` (n, 3) to the path."""
        points = np.atleast_2d(np.asarray(points, dtype=float))
        _, nearest = self._tree.query(points, k=2)
        last = len(self.vertices) - 1
        best = np.full(len(points), np.inf)
        pairs = [(v - 1, v) for v in nearest.T] + [(v, v + 1) for v in nearest.T]
        for a, b in pairs:
            a, b = np.clip(a, 0, last), np.clip(b, 0, last)
            pa, pb = self.vertices[a], self.vertices[b]
            seg = pb - pa
            den = np.maximum(np.einsum('ij,ij->i', seg, seg), 1e-300)
            u = np.clip(np.einsum('ij,ij->i', points - pa, seg) / den, 0.0, 1.0)
            best = np.minimum(best, np.linalg.norm(points - (pa + u[:, None] * seg), axis=1))
        return best
