"""Clamped B-spline trajectories with boundary conditions and time scaling.

A trajectory of ``na`` coordinates over a duration ``tf`` (s) is
``q(t) = sum_l c_l B_l(t / tf)`` with a clamped B-spline basis ``B_l`` of degree
``k`` (>= 5, so accelerations are C^3-smooth) on the normalised time
``s = t / tf`` in [0, 1], ``n`` control points per coordinate. Then::

    q_dot(t)  = (1 / tf)   sum_l c_l B_l'(s)
    q_ddot(t) = (1 / tf^2) sum_l c_l B_l''(s)

Position, velocity and acceleration at both ends fix the first three and the
last three control points (clamped knots); the remaining ``n - 6`` per
coordinate are the decision variables. Everything is linear in the control
points; :class:`SplineBasis` gives the sampled basis matrices.

Rates between samples (:func:`rate_hull`): the first derivative ``dq/ds`` is a
spline of degree ``k - 1`` whose control points are differences of the ``c_l``.
Inserting knots into it (each knot interval cut into ``sub`` pieces) gives more
control points, each a fixed linear combination of the ``c_l``, that describe
the same curve. Their convex hull contains the curve, so for any fixed weights
``w``, ``w . q_dot(t) <= max_h w . P_h / tf`` at every t, not only at the
samples; the bound tightens as O(1 / sub^2).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from itertools import pairwise

import numpy as np
from scipy.interpolate import BSpline

from .errors import ExcavatorPinError

__all__ = ["BoundaryConditions", "SplineBasis", "SplineTrajectory", "rate_hull"]


@dataclass(frozen=True)
class BoundaryConditions:
    """Position, velocity and acceleration at both ends, each (na,) (SI units)."""

    q0: np.ndarray
    q1: np.ndarray
    v0: np.ndarray | None = None
    v1: np.ndarray | None = None
    a0: np.ndarray | None = None
    a1: np.ndarray | None = None

    def arrays(self) -> tuple[np.ndarray, ...]:
        na = len(self.q0)
        z = np.zeros(na)
        return tuple(
            np.asarray(x if x is not None else z, dtype=float)
            for x in (self.q0, self.q1, self.v0, self.v1, self.a0, self.a1)
        )


class SplineBasis:
    """Clamped B-spline basis of degree ``k`` with ``n`` control points, sampled on a grid.

    Args:
        n: control points per coordinate (>= 7 so that at least one is free).
        k: degree (>= 5).
        s: (M,) normalised sample times in [0, 1].
    """

    def __init__(self, n: int, k: int, s: np.ndarray):
        if k < 5:
            raise ExcavatorPinError(f"spline degree must be >= 5 (smooth accelerations), got {k}")
        if n < 7 or n < k + 1:
            raise ExcavatorPinError(f"need at least max(7, degree + 1) = {max(7, k + 1)} control points, got {n}")
        self.n, self.k = n, k
        s = np.ascontiguousarray(s, dtype=float)
        # the same basis on the same grid is built by every problem on it (a polish: 8 per cycle, about 6 ms)
        self.knots, self.s, self.B0, self.B1, self.B2 = _sampled(n, k, s.tobytes())
        self.fixed = np.array([0, 1, 2, n - 3, n - 2, n - 1])
        # per end, the inverse of the basis and its two derivatives there in the end's three control points
        self._end_inverse = _end_inverses(n, k)
        self.free = np.arange(3, n - 3)

    def fixed_points(self, bc: BoundaryConditions, tf: float) -> np.ndarray:
        """The six fixed control points (6, na) from the boundary conditions at duration tf."""
        q0, q1, v0, v1, a0, a1 = bc.arrays()
        out = np.empty((6, len(q0)))
        # start: rows use control points 0, 1, 2; end: n-3, n-2, n-1 (each the inverse of its 3 x 3 end matrix)
        for side, (q, v, a) in enumerate(((q0, v0, a0), (q1, v1, a1))):
            out[3 * side : 3 * side + 3] = self._end_inverse[side] @ np.stack([q, v * tf, a * tf * tf])
        return out

    def full(self, free: np.ndarray, fixed: np.ndarray) -> np.ndarray:
        """All control points (n, na) from free (n - 6, na) and fixed (6, na)."""
        C = np.empty((self.n, fixed.shape[1]))
        C[self.fixed] = fixed
        C[self.free] = free
        return C

    def fit_free(self, q: np.ndarray, fixed: np.ndarray) -> np.ndarray:
        """Least-squares free control points so that the sampled positions match q (M, na)."""
        rhs = q - self.B0[:, self.fixed] @ fixed
        return np.linalg.lstsq(self.B0[:, self.free], rhs, rcond=None)[0]


@lru_cache(maxsize=32)
def _end_inverses(n: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Per end (start, end), the (3, 3) inverse mapping (q, dq/ds, d2q/ds2) there to its three control points."""
    _, _, E0, E1, E2 = _sampled(n, k, np.array([0.0, 1.0]).tobytes())  # the basis at the two ends
    out = []
    for side, cols in enumerate(([0, 1, 2], [n - 3, n - 2, n - 1])):
        inv = np.linalg.inv(np.stack([E0[side, cols], E1[side, cols], E2[side, cols]]))
        inv.setflags(write=False)
        out.append(inv)
    return tuple(out)


@lru_cache(maxsize=128)
def _sampled(n: int, k: int, s_bytes: bytes) -> tuple[np.ndarray, ...]:
    """Knots, samples, and the basis and its two derivatives at the samples (read-only arrays)."""
    inner = np.linspace(0.0, 1.0, n - k + 1)[1:-1]
    knots = np.concatenate([np.zeros(k + 1), inner, np.ones(k + 1)])
    s = np.frombuffer(s_bytes, dtype=float).copy()
    spl = BSpline(knots, np.eye(n), k, extrapolate=False)
    out = (knots, s, *(np.nan_to_num(f(s)) for f in (spl, spl.derivative(1), spl.derivative(2))))
    for a in out:
        a.setflags(write=False)
    return out


def rate_hull(knots: np.ndarray, k: int, sub: int) -> np.ndarray:
    """The control points of the derivative spline, refined by knot insertion, as a map of the control points.

    Args:
        knots: clamped knot vector on [0, 1] of the degree-``k`` spline (n + k + 1 knots).
        k: its degree (>= 1).
        sub: pieces per knot interval after the insertion (1 = none).

    Returns:
        H, (nh, n): ``H @ C`` are the control points (nh, na) of ``dq/ds`` for the
        control points C (n, na); ``dq/ds`` at every s in [0, 1] is a convex
        combination of them (nonnegative weights summing to 1).
    """
    if sub < 1:
        raise ExcavatorPinError(f"rate_hull: sub = {sub!r}, expected at least 1 piece per knot interval")
    return _rate_hull(tuple(float(t) for t in knots), int(k), int(sub)).copy()


@lru_cache(maxsize=64)
def _rate_hull(knots: tuple, k: int, sub: int) -> np.ndarray:
    t = np.asarray(knots)
    n = len(t) - k - 1
    D = np.zeros((n - 1, n))  # derivative control points: k (c_(i+1) - c_i) / (t_(i+k+1) - t_(i+1))
    for i in range(n - 1):
        h = t[i + k + 1] - t[i + 1]
        if h > 0:
            D[i, i], D[i, i + 1] = -k / h, k / h
    if sub == 1:
        return D
    kd, td = k - 1, t[1:-1]
    u = np.unique(td)
    new = np.concatenate([np.linspace(a, b, sub + 1)[1:-1] for a, b in pairwise(u)])
    tr = np.sort(np.concatenate([td, new]))
    nr = len(tr) - kd - 1
    # the refined spline reproduces the original exactly: interpolate it at the refined Greville points
    g = np.array([tr[i + 1 : i + kd + 1].mean() for i in range(nr)]) if kd > 0 else 0.5 * (tr[:-1] + tr[1:])[:nr]
    Br = BSpline.design_matrix(g, tr, kd).toarray()
    Bo = BSpline.design_matrix(g, td, kd).toarray()
    return np.linalg.solve(Br, Bo) @ D


@dataclass
class SplineTrajectory:
    """A sampled spline trajectory.

    Attributes:
        knots: clamped knot vector on [0, 1].
        degree: spline degree.
        control_points: (n, na) control points.
        tf: duration (s).
    """

    knots: np.ndarray
    degree: int
    control_points: np.ndarray
    tf: float

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and accelerations (len(t), na) at times t in [0, tf]."""
        s = np.clip(np.asarray(t, dtype=float) / self.tf, 0.0, 1.0)
        spl = BSpline(self.knots, self.control_points, self.degree)
        return spl(s), spl.derivative(1)(s) / self.tf, spl.derivative(2)(s) / self.tf**2
