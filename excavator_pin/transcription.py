"""The discretised planning problem: spline samples, its constraint rows, chain rule to the control points.

:class:`_Problem` turns the free control points of one phase (and its
duration tf) into the samples ``Q, V, A`` on a grid of M samples of
``s = t / tf``, asks the client for efforts and constraint ratios, and
carries the client's derivatives through the linear spline maps to the
decision variables (no finite differences). Rows are the constraint ratios
flattened in the client's order (sample constraints ``(M, k)`` row-major,
then global ones).

Rate rows on the hull (``opts.rate_hull`` > 0): a sample constraint that
is a fixed linear combination of the rates, ``ratio = K @ v`` with constant K
(each flow, the 16 sign combinations of the total flow, the swing speed; found
by :func:`_rate_linear` from one probe evaluation of the client), is not
imposed on the samples but on the control points of the rate spline refined by
knot insertion, ``opts.rate_hull`` pieces per knot interval (at most about
:data:`HULL_MAX_PIECES` in all; :func:`~excavator_pin.spline.rate_hull`): ``K @ P_h / tf <= 1``
for every refined control point P_h bounds the curve at *every* time, so these
rows need neither the margin nor a finer grid. They are scaled by
``1 - margin`` so that every row of the problem has the same limit.

Evaluations: SLSQP asks for values at line-search trial points and for
derivatives at the accepted ones. A converging run accepts most trials, so
they are evaluated with derivatives at once; the min-time search's
feasibility solves (``stall > 0``) backtrack often, so their trials are
value-only and the derivatives are computed only where SLSQP asks (the
latest point of each kind is cached). The chain rule from the client's
derivatives to the decision variables runs only when SLSQP asks for them
(:class:`_Evaluated`): with the circuit hydraulics about a third of the
trial points are rejected (the default dig: 70 client evaluations with
derivatives, 44 chain rules).

Positional rows between the samples (an evaluation's ``between`` hook, e.g.
the truck) are appended after the client's own rows, at the re-check grid's
points between the samples (:mod:`excavator_pin.offgrid`), scaled so that
their limit ``1 - BETWEEN_MARGIN * margin`` reads as ``1 - margin``; the
evaluation's ``smooth`` mask marks those off a sharp feature, which the
screening may leave out of a run.

The screened SLSQP runs on these rows, the relative stop and the BLAS thread
limit are :mod:`excavator_pin.screening`'s (:func:`run_slsqp` and
:func:`blas_threads` are re-exported here).
"""

from __future__ import annotations

import functools
import logging
import math

import numpy as np

from . import offgrid
from .errors import ExcavatorPinError
from .offgrid import _rate_linear, between_stencil, chain_between
from .problem import Evaluation, PlanningClient
from .screening import blas_threads, run_slsqp  # noqa: F401 (re-exported: the planner's and benchmarks' imports)
from .spline import BoundaryConditions, SplineBasis, rate_hull

__all__: list[str] = []

log = logging.getLogger(__name__)

#: the limit of a rate row on the hull (it bounds the curve everywhere, so no margin is needed)
HULL_LIMIT = 1.0
#: the rate spline is cut into at most about this many pieces in all (with many control points the knot
#: intervals are short: 8 pieces each at 24 control points gave 156 refined control points x 26 rows,
#: and SLSQP's subproblem grew with them; 40 keeps 8 per interval up to 10 control points)
HULL_MAX_PIECES = 40


@functools.lru_cache(maxsize=32)
def _weights(M: int) -> np.ndarray:
    """Quadrature weights (sum 1) on M uniform samples of [0, 1]: Simpson for odd M, trapezoidal else.

    Cached (the re-checks and the motion library's queries ask for the same M again): read-only.
    """
    w = np.ones(M)
    if M % 2 == 1 and M >= 3:
        w[1:-1:2], w[2:-1:2] = 4.0, 2.0
        w /= 3.0 * (M - 1)
    else:
        w[0] = w[-1] = 0.5
        w /= M - 1
    w.setflags(write=False)
    return w


class _Problem:
    """The discretised problem for one client, boundary conditions and options.

    ``opts`` is a :class:`~excavator_pin.planner.PlannerOptions` (its
    ``control_points``, ``degree``, ``margin`` and ``screen`` are used);
    ``samples`` is the size of the uniform grid; ``extra`` optional sample
    times s in (0, 1) added to it (where a dense re-check found a limit
    exceeded between the samples): constraints hold there too, the objective's
    quadrature stays the uniform grid's (weight 0 at the added samples).
    :attr:`M` is the number of samples in all. :meth:`select` restricts the
    derivative rows to a subset (see :func:`run_slsqp`); values are always for
    every row.
    """

    def __init__(
        self,
        client: PlanningClient,
        bc: BoundaryConditions,
        opts,
        samples: int,
        extra: np.ndarray | None = None,
        objective=None,
    ):
        self.client, self.bc, self.opts = client, bc, opts
        # objective hook (None = the squared normalised torque): obj(Q, V, tau, derivatives) -> (j (M,),
        # (dj_dq, dj_dv, dj_dtau) each (M, na), or None); J = tf sum_m w_m j_m (e.g. energyobjective)
        self.objective = objective
        self.M_uniform = samples
        base = np.linspace(0.0, 1.0, samples)
        extra = np.zeros(0) if extra is None else np.asarray(extra, dtype=float).reshape(-1)
        extra = np.unique(extra[(extra > 0.0) & (extra < 1.0)])
        extra = extra[np.concatenate([[True], np.diff(extra) > 1e-9])] if extra.size else extra  # no near-twins
        self.extra = extra[np.min(np.abs(extra[:, None] - base[None, :]), axis=1, initial=1.0) > 1e-9]
        s = np.concatenate([base, self.extra])
        order = np.argsort(s, kind="stable")
        self.M = len(s)
        self.basis = SplineBasis(opts.control_points, opts.degree, s[order])
        self.w = np.concatenate([_weights(samples), np.zeros(len(self.extra))])[order]
        self.na = client.na
        self.nfree = len(self.basis.free)
        self.nx = self.nfree * self.na
        self.rows: np.ndarray | None = None  # sorted row indices whose derivatives are computed; None = all
        self._cache: dict = {}  # the latest value-only (False) and derivative (True) evaluation
        self._fixed: tuple | None = None  # (tf, fixed control points at tf)
        self._bfree: tuple | None = None  # (tf, free basis columns; see _blocks)
        self._rowidx: tuple | None = None  # (constraint sizes, selected rows per constraint)
        self.n_evals = 0  # client evaluations
        self.n_derivative_evals = 0  # of which with derivatives
        self._hull: tuple | None = None  # (names, {constraint index: K scaled}, H) once known; see _hull_rows
        self._stencil: tuple | None = None  # (t, nodes, weights, W) of the rows between samples; see _between

    def _hull_rows(self) -> tuple:
        """The rate rows on the hull: (client's constraint names, {index: K (1 - margin) / HULL_LIMIT}, H (nh, n))."""
        if self._hull is None:
            sub = int(getattr(self.opts, "rate_hull", 0))
            if sub <= 0:
                self._hull = ([], {}, None)
            else:
                names, lin = _rate_linear(self.client, self.bc)
                scale = (1.0 - self.opts.margin) / HULL_LIMIT
                intervals = len(np.unique(self.basis.knots)) - 1
                sub = max(1, min(sub, math.ceil(HULL_MAX_PIECES / intervals)))
                H = rate_hull(self.basis.knots, self.basis.k, sub)
                self._hull = (names, {i: K * scale for i, K in lin.items()}, H)
        return self._hull

    def _between(self) -> tuple:
        """The re-check grid's points between the samples and their interpolation stencil (offgrid.between_stencil)."""
        if self._stencil is None:
            Md = self.opts.dense_factor * (self.M_uniform - 1) + 1  # the grid of recheck._finish
            self._stencil = between_stencil(self.basis.s, np.linspace(0.0, 1.0, Md))
        return self._stencil

    def _between_scale(self) -> float:
        """Rows between the samples are scaled so that their limit 1 - BETWEEN_MARGIN margin reads as 1 - margin."""
        m = self.opts.margin
        return (1.0 - m) / (1.0 - offgrid.BETWEEN_MARGIN * m)

    def select(self, rows: np.ndarray | None) -> None:
        """Compute derivatives for these rows only (sorted indices into the flattened ratios; None = all)."""
        self.rows = None if rows is None else np.asarray(rows, dtype=np.intp)
        self._rowidx = None
        hit = self._cache.pop(True, None)
        if hit is not None:  # its derivatives were of the old rows; its values hold (the re-check reads them)
            self._cache[False] = hit

    def controls(self, x: np.ndarray, tf: float) -> np.ndarray:
        if self._fixed is None or self._fixed[0] != tf:
            self._fixed = (float(tf), self.basis.fixed_points(self.bc, tf))
        return self.basis.full(x.reshape(self.nfree, self.na), self._fixed[1])

    def samples_of(self, C: np.ndarray, tf: float):
        b = self.basis
        return b.B0 @ C, b.B1 @ C / tf, b.B2 @ C / tf**2

    def evaluate(self, x: np.ndarray, tf: float, derivatives: bool = True) -> dict:
        """Efforts, objective J and every constraint ratio at (x, tf); with derivatives, their gradients.

        Returns a dict with ``C, Q, V, A, ev`` (the client's
        :class:`~excavator_pin.problem.Evaluation`), ``J`` (s), ``ratio`` (all
        rows), ``is_global`` (row mask) and, with derivatives, ``dJ`` (nx,),
        ``dJ_dtf``, ``dratio`` (rows of :attr:`rows`, nx) and ``dratio_dtf``.
        """
        key = (x.tobytes(), float(tf))
        hit = self._cache.get(True)
        if hit is not None and hit["key"] == key:
            return hit
        if not derivatives:
            hit = self._cache.get(False)
            if hit is not None and hit["key"] == key:
                return hit
        C = self.controls(x, tf)
        Q, V, A = self.samples_of(C, tf)
        ev: Evaluation = self.client.evaluate(Q, V, A, derivatives)
        self.n_evals += 1
        self.n_derivative_evals += bool(derivatives)
        tm = self.client.tau_max
        r = ev.tau / tm
        obj = None
        if self.objective is None:
            J = tf * float(np.sum(self.w * np.sum(r * r, axis=1)))
        else:
            j, obj = self.objective(Q, V, ev.tau, derivatives)
            J = tf * float(np.sum(self.w * j))
        out = {"key": key, "C": C, "Q": Q, "V": V, "A": A, "ev": ev, "J": J, "obj_partials": obj}
        names, hull, H = self._hull_rows()
        if hull and [c.name for c in ev.constraints] != names:
            raise ExcavatorPinError(
                f"the client's constraints changed between evaluations: {names}, "
                f"then {[c.name for c in ev.constraints]}"
            )
        Vh = H @ C / tf if hull else None  # rate-spline control points (nh, na), see rate_hull
        ratios, slices, sizes, glob, start = [], [], [], [], 0
        for i, c in enumerate(ev.constraints):
            r_c = (Vh @ hull[i].T) if i in hull else c.ratio
            ratios.append(r_c.reshape(-1))
            slices.append((c.name, start, start + r_c.size))
            sizes.append((r_c.size, 1 if c.is_global else r_c.shape[1]))
            glob.append(c.is_global)
            start += r_c.size
        between = []  # positional rows between the samples (offgrid), after the client's own rows
        if offgrid.BETWEEN_ROWS and ev.between is not None and self._between()[0].size:
            between = ev.between(self._between()[3], derivatives)
            scale = self._between_scale()
            for b in between:
                r_b = b.ratio * scale
                ratios.append(r_b.reshape(-1))
                slices.append((b.name, start, start + r_b.size))
                sizes.append((r_b.size, r_b.shape[1]))
                glob.append(False)
                start += r_b.size
        out["between"] = between
        out["ratio"] = np.concatenate(ratios) if ratios else np.zeros(0)
        out["slices"] = slices  # (constraint name, first row, end row) of each constraint's rows
        out["sizes"] = tuple(sizes)
        out["is_global"] = (
            np.concatenate([np.full(r.size, g) for r, g in zip(ratios, glob)]) if ratios else np.zeros(0, dtype=bool)
        )
        # rows that screening may leave out whatever their value: rows between samples off a sharp feature
        plain = [b.sharp is None for b in between]
        out["smooth"] = (
            None
            if all(plain)
            else np.concatenate(
                [np.zeros(out["ratio"].size - sum(b.ratio.size for b in between), bool)]
                + [np.zeros(b.ratio.size, bool) if b.sharp is None else ~b.sharp.reshape(-1) for b in between]
            )
        )
        if derivatives:  # computed when first asked for (SLSQP asks at accepted points, not at rejected trials)
            out = _Evaluated(out)
            sel = self._row_index(out["sizes"])
            out.pending = functools.partial(self._derivatives, out, ev, tf, r, sel)
        self._cache[bool(derivatives)] = out
        return out

    def _blocks(self, tf: float):
        """The free columns of the basis matrices, B1 and B2 time-scaled, at duration tf (cached)."""
        if self._bfree is None or self._bfree[0] != tf:
            b = self.basis
            self._bfree = (float(tf), b.B0[:, b.free], b.B1[:, b.free] / tf, b.B2[:, b.free] / tf**2)
        return self._bfree[1:]

    def _row_index(self, sizes: tuple) -> list:
        """Per constraint: None (no row selected) or (sample, component) indices of its selected rows."""
        if self._rowidx is None or self._rowidx[0] != sizes:
            out, offset = [], 0
            for size, k in sizes:
                if self.rows is None:
                    idx = np.arange(size)
                else:
                    lo, hi = np.searchsorted(self.rows, [offset, offset + size])
                    idx = self.rows[lo:hi] - offset
                offset += size
                out.append(None if idx.size == 0 else (idx, *np.divmod(idx, k)))
            self._rowidx = (sizes, out)
        return self._rowidx[1]

    def _derivatives(self, out: dict, ev: Evaluation, tf: float, r: np.ndarray, sel: list | None = None) -> None:
        """``dJ``, ``dJ_dtf``, ``dratio`` and ``dratio_dtf`` of an evaluation (see :meth:`evaluate`); ``sel``:
        the selected rows per constraint (:meth:`_row_index`), None = those of :attr:`rows` now."""
        na, nx, nfree, M = self.na, self.nx, self.nfree, self.M
        V, A = out["V"], out["A"]
        tm = self.client.tau_max
        B0, B1, B2 = self._blocks(tf)
        # T[m, i, (l, j)] = d tau_i(m) / d x_(l, j)
        T = ev.dtau_dq[:, :, None, :] * B0[:, None, :, None]
        T += ev.dtau_dv[:, :, None, :] * B1[:, None, :, None]
        T += ev.dtau_da[:, :, None, :] * B2[:, None, :, None]
        if ev.dtau_dQ is not None:
            T += np.swapaxes(np.swapaxes(ev.dtau_dQ, 2, 3) @ B0, 2, 3)  # sum_n dtau_dQ[m,i,n,j] B0[n,l]
        T = T.reshape(M, na, nx)
        # d tau / d tf (time scaling of V and A; fixed control points assumed independent of tf)
        dT_tf = -(np.einsum("mij,mj->mi", ev.dtau_dv, V) + 2.0 * np.einsum("mij,mj->mi", ev.dtau_da, A)) / tf
        if self.objective is None:
            g = (self.w[:, None] * 2.0 * r / tm)[:, :, None]
            out["dJ"] = tf * np.sum(g * T, axis=(0, 1))
            out["dJ_dtf"] = out["J"] / tf + tf * float(np.sum(g[:, :, 0] * dT_tf))
        else:  # the hook's partials: through q = B0 C, v = B1 C / tf and tau(q, v, a)
            dq, dv, dt = (self.w[:, None] * d for d in out["obj_partials"])
            dJ = (B0.T @ dq + B1.T @ dv).reshape(nx) + np.einsum("mi,mix->x", dt, T)
            out["dJ"] = tf * dJ
            out["dJ_dtf"] = out["J"] / tf + tf * float(np.sum(dv * (-V / tf)) + np.sum(dt * dT_tf))
        rows, rows_tf = [], []
        _, hull, H = self._hull_rows()
        nc, between = len(ev.constraints), out["between"]
        for i, (c, rows_i) in enumerate(
            zip([*ev.constraints, *between], self._row_index(out["sizes"]) if sel is None else sel)
        ):
            if rows_i is None:
                continue
            idx, m, j = rows_i
            n = len(idx)
            if i >= nc:  # a row between the samples: positions only, of its interpolation nodes
                _, nodes, weights, _ = self._between()
                rows.append(chain_between(c, nodes, weights, rows_i, B0) * self._between_scale())
                rows_tf.append(np.zeros(n))
                continue
            if i in hull:  # rows K[j] @ H[m] C / tf on the hull (m: refined control point)
                K = hull[i]
                Hf = H[:, self.basis.free] / tf
                rows.append((Hf[m][:, :, None] * K[j][:, None, :]).reshape(n, nx))
                a, b = out["slices"][i][1:]
                rows_tf.append(-out["ratio"][a:b][idx] / tf)
                continue
            if c.is_global:
                rows.append(np.einsum("kmj,ml->klj", c.d_Q[idx], B0).reshape(n, nx))
                rows_tf.append(np.zeros(n))
                continue
            G = np.zeros((n, nfree, na))
            gtf = np.zeros(n)
            for d, B, S, f in ((c.d_q, B0, None, 0.0), (c.d_v, B1, V, 1.0), (c.d_a, B2, A, 2.0)):
                if d is not None:
                    dmj = d[m, j]
                    G += B[m][:, :, None] * dmj[:, None, :]
                    if S is not None:
                        gtf -= f * np.einsum("nj,nj->n", dmj, S[m]) / tf
            G = G.reshape(n, nx)
            if c.d_tau is not None:
                dt = c.d_tau[m, j]
                G += np.einsum("ni,nix->nx", dt, T[m])
                gtf += np.einsum("ni,ni->n", dt, dT_tf[m])
            rows.append(G)
            rows_tf.append(gtf)
        out["dratio"] = np.concatenate(rows) if rows else np.zeros((0, nx))
        out["dratio_dtf"] = np.concatenate(rows_tf) if rows_tf else np.zeros(0)

    def bounds(self) -> list[tuple[float, float]]:
        lo, hi = self.client.q_lower, self.client.q_upper
        return [(lo[i], hi[i]) for _ in range(self.nfree) for i in range(self.na)]


#: the entries of an evaluation dict that :meth:`_Problem._derivatives` fills
_DERIVATIVE_KEYS = frozenset(("dJ", "dJ_dtf", "dratio", "dratio_dtf"))


class _Evaluated(dict):
    """An evaluation with derivatives (see :meth:`_Problem.evaluate`): the chain rule to the decision
    variables (``dJ``, ``dJ_dtf``, ``dratio``, ``dratio_dtf``) runs on the first access of one of them
    (the same arithmetic as computing them at once)."""

    pending = None

    def __missing__(self, key):
        if key in _DERIVATIVE_KEYS and self.pending is not None:
            fill, self.pending = self.pending, None
            fill()
            return self[key]
        raise KeyError(key)


def _initial_x(prob: _Problem, tf: float, guess: np.ndarray | None) -> np.ndarray:
    """Free control points: from a guess path (M', na) or the straight quintic blend."""
    fixed = prob.basis.fixed_points(prob.bc, tf)
    if guess is None:
        q0, q1 = prob.bc.q0, prob.bc.q1
        s = prob.basis.s
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5
        guess = q0 + np.outer(blend, q1 - q0)
    guess = np.asarray(guess, dtype=float)
    if guess.shape[0] != prob.M or prob.extra.size:
        sg = np.linspace(0.0, 1.0, guess.shape[0])
        guess = np.column_stack([np.interp(prob.basis.s, sg, guess[:, i]) for i in range(prob.na)])
    x = prob.basis.fit_free(guess, fixed)
    lo, hi = prob.client.q_lower, prob.client.q_upper
    return np.clip(x, lo, hi).reshape(-1)
