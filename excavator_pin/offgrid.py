"""Constraint rows off the sample grid: rate rows on the rate spline's hull, positional rows between samples.

Rate rows (:func:`_rate_linear`): a sample constraint that is a fixed linear
combination of the rates is imposed on the refined control points of the rate
spline instead of the samples (:class:`~excavator_pin.transcription._Problem`,
``PlannerOptions.rate_hull``); this module finds them from one probe
evaluation of the client.

Positional rows between the samples (:func:`between_stencil`,
:func:`chain_between`): a positional constraint with a sharp peak in time,
such as the bucket's outline passing over the truck's edge, can exceed its
limit by several percent between two samples while holding at both (the
default lift: 'truck' 1.0855 between samples on the 151-sample re-check grid).
A client whose evaluation has a :attr:`~excavator_pin.problem.Evaluation.between`
hook evaluates such a constraint at the points of the re-check grid between
the samples, from its geometric quantities interpolated in time from the four
nearest samples (cubic Lagrange interpolation: error O(h^4) in the sample
step h, against the constraint's own sharpness that the samples miss). The
optimiser imposes these rows like the samples' (``ratio <= 1 - margin``,
:data:`BETWEEN_MARGIN`), so a solve does not have to fail the dense re-check
to learn where the bucket dips between samples. The dense re-check still
evaluates the constraint itself at every one of its points.
"""

from __future__ import annotations

import weakref

import numpy as np

from .problem import Between, PlanningClient
from .spline import BoundaryConditions

__all__: list[str] = []

#: impose the rows of an evaluation's ``between`` hook (False: the samples' rows only, as before)
BETWEEN_ROWS = True
#: rows between the samples ask ``ratio <= 1 - BETWEEN_MARGIN * margin`` (1: the samples' margin; 0: none)
BETWEEN_MARGIN = 1.0
#: the between rows are interpolated from this many consecutive samples (4: cubic)
BETWEEN_NODES = 4
#: a re-check grid point closer than this (in s) to a sample is that sample's, not between samples
_ON_SAMPLE = 1e-9

#: a constraint counts as a fixed linear combination of the rates if the probe reproduces it this closely
_LINEAR_TOL = 1e-12

_RATE_LINEAR: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _rate_linear(client: PlanningClient, bc: BoundaryConditions) -> tuple[list[str], dict[int, np.ndarray]]:
    """The client's constraint names and, per index of a rate-linear sample constraint, its K (k, na).

    A constraint is rate-linear when it has a rate partial only (no position,
    acceleration, effort or global partials), the same at every sample, and
    its ratio is ``v @ K.T`` exactly on a probe of three samples with rates of
    both signs (at the end poses and their midpoint). Cached per client. A
    wrong answer could not make a solve pass unchecked: the dense re-check
    evaluates the client's own ratios.
    """
    try:
        hit = _RATE_LINEAR.get(client)
    except TypeError:  # not weak-referenceable: probe every time
        hit = None
    if hit is not None:
        return hit
    q0, q1 = (np.asarray(q, float) for q in (bc.q0, bc.q1))
    na = len(q0)
    Q = np.vstack([q0, 0.5 * (q0 + q1), q1])
    span = np.asarray(client.q_upper, float) - np.asarray(client.q_lower, float)
    span = np.where(np.isfinite(span) & (span > 0), span, 1.0)
    V = 0.1 * span * np.sin(1.0 + np.arange(3 * na).reshape(3, na))
    ev = client.evaluate(Q, V, np.zeros_like(V), True)
    names, lin = [c.name for c in ev.constraints], {}
    for i, c in enumerate(ev.constraints):
        d = c.d_v
        if c.is_global or d is None or any(x is not None for x in (c.d_q, c.d_a, c.d_tau, c.d_Q)):
            continue
        d = np.asarray(d, float)
        if d.shape != (3, c.ratio.shape[1], na) or not np.all(d == d[0]):
            continue
        r = np.asarray(c.ratio, float)
        if np.all(np.isfinite(r)) and np.max(np.abs(r - V @ d[0].T)) <= _LINEAR_TOL * max(1.0, np.max(np.abs(r))):
            lin[i] = d[0].copy()
    out = (names, lin)
    try:
        _RATE_LINEAR[client] = out
    except TypeError:
        pass
    return out


def between_stencil(s: np.ndarray, dense: np.ndarray, nodes: int = BETWEEN_NODES) -> tuple[np.ndarray, ...]:
    """The points of ``dense`` strictly between the samples ``s`` and their interpolation from the samples.

    Args:
        s: (M,) sorted sample times (normalised, 0 .. 1).
        dense: (K,) the re-check grid's times.
        nodes: samples per point (consecutive, those around the point's interval, shifted inside the grid).

    Returns:
        ``(t, idx, w, W)``: t (P,) the dense times farther than 1e-9 from every sample; idx (P, nodes)
        the samples each is interpolated from; w (P, nodes) the Lagrange weights (each row sums to 1
        and reproduces polynomials of degree < nodes exactly); W (P, M) the same as a matrix.
    """
    s = np.asarray(s, float)
    dense = np.asarray(dense, float)
    M = len(s)
    S = min(int(nodes), M)
    if M < 2:
        return np.zeros(0), np.zeros((0, S), dtype=np.intp), np.zeros((0, S)), np.zeros((0, M))
    near = np.min(np.abs(dense[:, None] - s[None, :]), axis=1)
    t = dense[(near > _ON_SAMPLE) & (dense > s[0]) & (dense < s[-1])]
    m = np.clip(np.searchsorted(s, t) - 1, 0, M - 2)  # interval [s_m, s_m+1] of each point
    first = np.clip(m - (S - 2) // 2, 0, M - S)
    idx = first[:, None] + np.arange(S)[None, :]
    sn = s[idx]  # (P, S)
    w = np.ones((len(t), S))
    for j in range(S):
        for k in range(S):
            if k != j:
                w[:, j] *= (t - sn[:, k]) / (sn[:, j] - sn[:, k])
    W = np.zeros((len(t), M))
    np.put_along_axis(W, idx, w, axis=1)
    return t, idx, w, W


def chain_between(b: Between, idx: np.ndarray, w: np.ndarray, rows: tuple, B0: np.ndarray) -> np.ndarray:
    """d ratio / d x (n, nfree * na) of the selected rows of a :class:`~excavator_pin.problem.Between`.

    ``rows`` = (row indices, point p, component j) of the selected rows; ``idx``, ``w`` (P, S) the
    samples of each point and their weights (:func:`between_stencil`); ``B0`` (M, nfree) the free
    columns of the position basis. Row (p, j) is ``sum_s w[p, s] B0[idx[p, s]] (x) d_point[p, j] @
    d_feature[idx[p, s], j]``.
    """
    _, p, j = rows
    nodes = idx[p]  # (n, S)
    g = np.matmul(b.d_point[p, j][:, None, None, :], b.d_feature[nodes, j[:, None]])[:, :, 0, :]  # (n, S, na)
    Bw = B0[nodes] * w[p][:, :, None]  # (n, S, nfree)
    return np.matmul(Bw.transpose(0, 2, 1), g).reshape(len(p), -1)
