"""Minimum time by the paper's line search on tf (eq. 28-29), bracketed by the direct formulation.

The paper finds the minimum time of a phase by searching the duration tf of
the minimum-torque problem: shorter while it is feasible, longer while it is
not. A local solver that fails at some tf does not prove that tf is
infeasible, and taking it as proof let the search stop 35 % above a feasible
duration (a truck behind the machine). Here:

* **Feasible** at tf means a trajectory that holds the optimised problem's
  limits (``ratio <= 1 - margin`` on its grid) and passes the dense re-check
  (:data:`~excavator_pin.recheck.RATIO_TOL`), converged or not: the
  trajectory is the proof. A start that already holds them at tf (time-scaled)
  proves tf without a solve.
* **Infeasible** at tf only when the minimum-torque solves from every start
  fail: the shortest feasible duration's trajectory and each direct
  formulation's (below), time-scaled to tf (with zero boundary velocities
  and accelerations the free control points stay the same), and the cold
  start (the script's guess or the quintic blend) unless a direct solve
  from the cold start converged: that solve already looked for shorter
  durations from there, and stopped at its own minimum (at or above the
  bracket's upper end). Durations below the client's rigorous lower bound
  ``min_duration`` are infeasible without a solve.
* **Bracket.** The direct formulation
  (:func:`~excavator_pin.planner.solve_min_time_direct`) runs first, from
  the script's start, and again from the cold start time-scaled to
  :data:`COLD_DIRECT` x its duration (its minima are local: on the default
  dig the first stops at 2.343 s, the second at 2.287 s). The shorter of
  the two that holds the margin, re-checked, is a feasible upper end; the
  search steps down from it by factors ``(1 - tf_tol)^n``, n = 1, 2, 4, ...
  (at most :data:`_MAX_STEP` in one step) while it stays feasible, until a
  duration is infeasible, then bisects geometrically, and stops as soon as
  the bracket is within ``tf_tol`` (one judged duration when the direct
  result is the minimum). So the result is never longer than the direct
  one, and a shorter one means the direct formulation from the script's
  start stopped at a local minimum (the message says so and which start
  found it). Without a direct result (both failed, or the boundary
  velocities are not zero) the paper's bracketing by factors 0.8 / 1.25
  from the script's tf finds the bracket, and the message says it was not
  bracketed.
* **Result.** The shortest feasible duration is solved to convergence (full
  ``maxiter``) from its trajectory. If that solve does not converge, the
  direct formulation's converged trajectory is returned when it is at that
  duration; else the shortest converged duration, labelled "not proven
  minimal". A result at which no limit is active is "not a minimum time".
  Both conditions are recorded in ``PhaseResult.flags`` as well as in the
  message (:data:`~excavator_pin.recheck.NOT_PROVEN_MINIMAL`,
  :data:`~excavator_pin.recheck.NOT_A_MINIMUM`).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import replace

import numpy as np

from .planner import (
    _NEAR_FEASIBLE,
    REFINE_SCREEN,
    PlannerOptions,
    solve_min_time_direct,
    solve_min_torque,
    with_blas_threads,
)
from .problem import PlanningClient
from .recheck import NOT_A_MINIMUM, NOT_PROVEN_MINIMAL, PhaseResult, _finish, _precheck, add_flag
from .spline import BoundaryConditions
from .transcription import _initial_x, _Problem

__all__ = ["solve_min_time"]

#: the largest step (fraction of tf) of the descent from the direct result
_MAX_STEP = 0.2
#: the bracket's second direct solve starts from the cold start time-scaled to this fraction of the first
#: one's duration (of ``tf_guess`` if the first failed); None = only the first. Over the 12 scenario
#: scripts (48 phases) this start found a shorter minimum than the script's in 10 phases with the circuit
#: hydraulics (the dig of 8 scripts: 2.287 s against 2.343 s) and 1 with Table 1, a longer one in 3 and
#: 1 (< 0.3 %), the first solve's in the rest; the shorter of the two brackets the search
COLD_DIRECT: float | None = 0.9
#: two direct results are the same minimum when their durations agree to this (relative) and their free
#: control points to DUPLICATE_X (rad, m): one of them is a start, not both
DUPLICATE_TF = 1e-7
DUPLICATE_X = 1e-5


class _NotSolved:
    success = False
    message = "time-scaled start, not optimised"


class _Search:
    """State of one search: the durations tried, the starts, the shortest feasible result."""

    def __init__(self, client, bc, opts: PlannerOptions, guess, phase: str, progress):
        self.client, self.bc, self.opts, self.guess = client, bc, opts, guess
        self.phase, self.progress = phase, progress
        self.inner = replace(opts, maxiter=min(opts.maxiter, opts.search_maxiter))
        self.tried: list[tuple[float, bool]] = []
        self.iters = 0
        self.level = 0  # grid doublings the search has needed so far
        self.extra = np.zeros(0)  # samples added by the solves so far (s in (0, 1)), kept for the next ones
        self.best: PhaseResult | None = None  # shortest feasible
        self.best_converged: PhaseResult | None = None  # shortest converged and feasible
        # distinct direct results holding the margin, the shortest first: (name, x, tf)
        self.directs: list[tuple[str, np.ndarray, float]] = []
        self.cold_covered = False  # a direct solve from the cold start converged (holding the margin)
        self.failed_starts: dict[float, list[str]] = {}  # infeasible tf -> the starts that failed there
        # a rigorous lower bound on tf from the client (e.g. flow limits), if it has one
        self.bound = float(client.min_duration(bc.q0, bc.q1)) if hasattr(client, "min_duration") else 0.0

    def grid(self, k: int) -> int:
        return (self.opts.samples - 1) * 2**k + 1

    def accept(self, r: PhaseResult) -> None:
        """Record a feasible result."""
        self.level = max(self.level, round(math.log2((r._samples - 1) / (self.opts.samples - 1))))
        added = getattr(r, "added_samples", None)
        if added is not None and len(added):
            self.extra = np.union1d(self.extra, added)
        if self.best is None or r.tf < self.best.tf:
            self.best = r
        if r.success and (self.best_converged is None or r.tf < self.best_converged.tf):
            self.best_converged = r

    def starts(self) -> list[tuple[str, np.ndarray | None]]:
        out: list[tuple[str, np.ndarray | None]] = []
        if self.best is not None and not any(_same(self.best._x, self.best.tf, x, tf) for _, x, tf in self.directs):
            out.append(("the shortest feasible duration's trajectory", self.best._x))
        for name, x, _ in self.directs:
            out.append((name, x))
        if not self.cold_covered:
            out.append(("the cold start", None))
        return out

    def as_is(self, tf: float, x: np.ndarray) -> PhaseResult:
        """The start x time-scaled to tf, checked like a solution (no solve)."""
        o = replace(self.opts, samples=self.grid(self.level))
        prob = _Problem(self.client, self.bc, o, o.samples, self.extra)
        r = _finish(prob, x, tf, _NotSolved, "min-torque", self.phase, time.perf_counter(), 0)
        r._x, r._samples, r.added_samples = x, prob.M_uniform, prob.extra
        return r

    def record(self, tf: float, ok: bool) -> None:
        self.tried.append((float(tf), bool(ok)))
        if self.progress is not None:
            self.progress(tf, ok)

    def judge(self, tf: float, persist: bool = False) -> PhaseResult | None:
        """A feasible result at tf, or None when the solves from every start fail (or tf < the bound)."""
        opts = self.opts
        if tf < self.bound:
            self.record(tf, False)
            self.failed_starts[float(tf)] = [f"below the lower bound {self.bound:.3f} s"]
            return None
        starts = self.starts()
        for _, x in starts:  # value-only: a start that already holds every limit at tf proves it
            if x is not None:
                r = self.as_is(tf, x)
                if r._holds_margin:
                    self.accept(r)
                    self.record(tf, True)
                    return r
        for _, x in starts:
            if x is None:
                # the cold start: the full budget before anything is known, else the search budget; the
                # base grid (refined only if a solve converges there but fails the dense re-check)
                o = opts if self.best is None else self.inner
            else:
                # a time-scaled converged trajectory: its active rows are known, so the screen of a warm
                # refinement (REFINE_SCREEN); rows left out that break are put back as ever. On the default
                # cycle's proofs at tf (1 - tf_tol) (all infeasible) 0.48 -> 0.20 s CPU: fewer screening
                # restarts, and SLSQP finds the linearised rows incompatible sooner
                o = replace(self.inner, samples=self.grid(self.level), refine=opts.refine - self.level)
                o = replace(o, screen=max(opts.screen, min(REFINE_SCREEN, 0.9 * (1.0 - opts.margin))))
            r = solve_min_torque(
                self.client,
                self.bc,
                tf,
                options=o,
                guess=self.guess if x is None else None,
                x0=x,
                phase=self.phase,
                stall=0 if self.best is None else opts.search_stall,  # the first solve may take its time
                extra_samples=self.extra,
            )
            self.iters += r.iterations
            near = max(r.constraint_ratios.values(), default=math.inf) <= 1.0 + _NEAR_FEASIBLE
            if persist and near and not r._holds_margin and not r._converged and o.maxiter < opts.maxiter:
                # a bracketing step (20 % shorter) that ends nearly feasible may only need more than the
                # search budget: go on up to maxiter iterations in all
                r = solve_min_torque(
                    self.client,
                    self.bc,
                    tf,
                    options=replace(o, maxiter=opts.maxiter - o.maxiter),
                    x0=r._x,
                    phase=self.phase,
                    extra_samples=np.union1d(self.extra, getattr(r, "added_samples", np.zeros(0))),
                )
                self.iters += r.iterations
            if r._holds_margin:
                self.accept(r)
                self.record(tf, True)
                return r
        self.failed_starts[float(tf)] = [name for name, _ in starts]
        self.record(tf, False)
        return None


@with_blas_threads
def solve_min_time(
    client: PlanningClient,
    bc: BoundaryConditions,
    tf_guess: float,
    *,
    options: PlannerOptions | None = None,
    guess: np.ndarray | None = None,
    phase: str = "motion",
    progress=None,
    start_label: str | None = None,
    end_label: str | None = None,
    direct: PhaseResult | bool | None = None,
) -> PhaseResult:
    """Minimum time by a line search on tf around the minimum-torque problem, bracketed by the direct result.

    See the module docstring for what counts as feasible and infeasible, the
    bracket and the result. The search stops as soon as the bracket [lo, hi]
    (lo infeasible, hi feasible) is within ``options.tf_tol * hi``.

    Args:
        client, bc, options, guess, phase: as for :func:`~excavator_pin.planner.solve_min_torque`.
        tf_guess: duration (s) the direct formulation and, without it, the bracketing start from.
        progress: optional ``progress(tf, feasible)`` after each duration judged.
        start_label, end_label: how messages name the end poses.
        direct: a :func:`~excavator_pin.planner.solve_min_time_direct` result for the same
            problem, to bracket with instead of solving it again; None or True = solve it here;
            False = the paper's search alone, without the bracket (the message says so).

    Returns:
        A :class:`~excavator_pin.recheck.PhaseResult` (mode "min-time"); ``evaluations``
        lists every (tf, feasible) judged (the direct results' first: from the
        script's start, then from the cold start). A fixed end pose
        that breaks a limit, no feasible duration up to about 20 x ``tf_guess``, or a
        result at which no limit is active give ``success = False`` with the reason.
    """
    opts = options
    t0 = time.perf_counter()
    failed = _precheck(client, bc, tf_guess, opts, guess, phase, "min-time", t0, (start_label, end_label))
    if failed is not None:
        return failed
    S = _Search(client, bc, opts, guess, phase, progress)
    zero_bc = all(v is None or not np.any(np.asarray(v) != 0) for v in (bc.v0, bc.v1, bc.a0, bc.a1))
    skip = direct is False
    labels = {"phase": phase, "start_label": start_label, "end_label": end_label}
    given = direct is not None and direct is not True and not skip
    if skip:
        direct = None
    elif given:
        direct = copy.copy(direct)  # the caller's result stays as it is
    elif zero_bc:
        direct = solve_min_time_direct(client, bc, tf_guess, options=opts, guess=guess, **labels)
        S.iters += direct.iterations
    else:
        direct = None
    cold, tf_cold = None, math.nan  # the second direct solve, from the cold start
    if direct is not None and COLD_DIRECT:
        holds = getattr(direct, "_holds_margin", False)
        tf_cold = COLD_DIRECT * (direct.tf if holds else float(tf_guess))
        cold = solve_min_time_direct(client, bc, tf_cold, options=opts, guess=guess, **labels)
        S.iters += cold.iterations
    lo = hi = None
    found = _bracket(S, direct, cold)
    if skip:
        bracket = "not bracketed: the direct formulation was not asked for"
    elif found:
        hi = S.best.tf
        bracket = _bracket_text(S, direct, cold, tf_cold, "given" if given else "from the script's start")
    elif direct is not None and getattr(direct, "_feasible", False):
        bracket = (
            f"not bracketed: the direct formulation's {direct.tf:.3f} s holds the limits but not the "
            f"optimisation margin ({direct.message})"
        )
    elif direct is not None:
        bracket = f"not bracketed: the direct formulation failed ({direct.message})"
    else:
        bracket = "not bracketed: the direct formulation needs zero boundary velocities and accelerations"
    tol = opts.tf_tol

    def narrow(lo: float, hi: float) -> bool:
        return hi - lo <= tol * hi * (1.0 + 1e-9)

    if hi is not None:
        # step down from the direct result by (1 - tol)^n, n = 1, 2, 4, ..., until a duration is infeasible:
        # the bracket is then (1 - tol)^n wide, which n/2, n/4, ... geometric bisections close to 1 - tol
        n = 1
        for _ in range(30):
            t = hi * (1.0 - tol) ** n
            if t < S.bound:
                lo = S.bound
                S.failed_starts[lo] = []  # no solve: nothing is shorter than the bound
                break
            if S.judge(t) is None:
                lo = t
                break
            hi = t
            if (1.0 - tol) ** (2 * n) >= 1.0 - _MAX_STEP:
                n *= 2
        else:
            lo = hi
    else:
        tf = max(float(tf_guess), 1.1 * S.bound)
        if S.judge(tf) is not None:
            hi = tf
            for _ in range(12):
                tf *= 0.8
                if S.judge(tf, persist=True) is None:
                    lo = tf
                    break
                hi = tf
            if lo is None:  # every shrink step was feasible: stop at the shortest tried
                lo = hi
        else:
            lo = tf
            for _ in range(14):
                tf *= 1.25
                if S.judge(tf) is not None:
                    hi = tf
                    break
                lo = tf
            if hi is None:
                out = S.as_is(tf, direct._x if direct is not None else _cold_x(S, tf))
                out.success, out.mode = False, "min-time"
                out.message = (
                    f"no feasible duration found up to {tf:.2f} s from "
                    f"{', '.join(S.failed_starts.get(float(tf), ['any start']))}; {bracket}"
                )
                out.active_constraints = []
                out.iterations, out.solve_time, out.evaluations = S.iters, time.perf_counter() - t0, S.tried
                return out
    while not narrow(lo, hi):
        mid = math.sqrt(lo * hi)  # geometric: the bracket's ratio halves in the exponent
        if S.judge(mid) is not None:
            hi = mid
        else:
            lo = mid
    out = _result(S, direct, lo, bracket)
    if out.success and not out.active_constraints:
        # at a minimum time some limit must bind; none does, so the search went astray
        out.success = False
        add_flag(out, NOT_A_MINIMUM)
        rest = out.message.replace("minimum time", "shortest feasible duration", 1)
        out.message = (
            f"not a minimum time: no limit is active at {out.tf:.3f} s, so shorter durations judged infeasible "
            f"were probably failures of the solver or of the grid (try more samples or refine); search: {rest}"
        )
    if out._samples > opts.samples and "refined" not in out.message:
        out.message += f" (optimisation grid refined to {out._samples} samples)"
    out.mode = "min-time"
    out.iterations = S.iters
    out.solve_time = time.perf_counter() - t0
    out.evaluations = S.tried
    # the direct bracket's BFGS matrix (free control points and tf): a library polish starts from it
    out._direct_hessian = getattr(_shortest_direct(direct, cold) or direct, "_hessian", None)
    return out


def _same(x, tf: float, y, tf_y: float) -> bool:
    """Whether two trajectories (free control points, duration s) are one minimum (:data:`DUPLICATE_TF`)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    return abs(tf - tf_y) <= DUPLICATE_TF * tf_y and x.shape == y.shape and np.max(np.abs(x - y)) <= DUPLICATE_X


def _holds(r) -> bool:
    return r is not None and bool(getattr(r, "_holds_margin", False))


def _shortest_direct(direct, cold):
    """The shorter of the two direct results that hold the margin (the first on a tie), or None."""
    held = [r for r in (direct, cold) if _holds(r)]
    return min(held, key=lambda r: r.tf) if held else None


def _bracket(S: _Search, direct, cold) -> bool:
    """Accept the direct results that hold the margin as feasible durations and starts; True if any does.

    The second is a start of its own only if it is not the first's minimum again (durations within
    :data:`DUPLICATE_TF`, control points within :data:`DUPLICATE_X`). A converged solve from the cold start
    stands for the cold start in the later judgements (:meth:`_Search.starts`).
    """
    names = ("the direct formulation's trajectory", "the direct formulation's trajectory from the cold start")
    for r, name in zip((direct, cold), names, strict=True):
        if not _holds(r):
            continue
        x = np.asarray(r._x, float)
        S.accept(r)
        S.record(r.tf, True)
        if not any(_same(x, r.tf, y, tf) for _, y, tf in S.directs):
            S.directs.append((name, x, r.tf))
    S.directs.sort(key=lambda d: d[2])  # the shortest first
    S.cold_covered = _holds(cold)
    return bool(S.directs)


def _bracket_text(S: _Search, direct, cold, tf_cold: float, start: str) -> str:
    """How the bracket's upper end was found, for the message."""
    if not _holds(cold):
        why = "" if cold is None else f"; from the cold start at {tf_cold:.3f} s it did not hold the limits"
        return f"bracketed by the direct formulation's {direct.tf:.3f} s{why}"
    if not _holds(direct):
        return (
            f"bracketed by the direct formulation's {cold.tf:.3f} s from the cold start at {tf_cold:.3f} s "
            f"(the first, {start}, did not hold the limits)"
        )
    if len(S.directs) == 1:
        return (
            f"bracketed by the direct formulation's {direct.tf:.3f} s ({start}, and the same minimum "
            f"from the cold start at {tf_cold:.3f} s)"
        )
    return (
        f"bracketed by the direct formulation's {direct.tf:.3f} s ({start}) and {cold.tf:.3f} s (from "
        f"the cold start at {tf_cold:.3f} s)"
    )


def _cold_x(S: _Search, tf: float) -> np.ndarray:
    return _initial_x(_Problem(S.client, S.bc, S.opts, S.opts.samples), tf, S.guess)


def _result(S: _Search, direct: PhaseResult | None, lo: float, bracket: str) -> PhaseResult:
    """The converged result at the shortest feasible duration (or the honest fallback)."""
    opts, best = S.opts, S.best
    if lo < best.tf:
        who = S.failed_starts.get(float(lo), [])
        if lo <= S.bound:
            below = f"nothing is shorter than the client's lower bound {S.bound:.3f} s (min_duration)"
        else:
            below = f"no feasible trajectory found at {lo:.3f} s" + (f" from {', '.join(who)}" if who else "")
    else:
        below = "search limit reached"
    if direct is not None and best.tf < direct.tf * (1.0 - opts.tf_tol) and _holds(direct):
        pct = 100 * (1 - best.tf / direct.tf)
        bracket += f"; {pct:.1f} % shorter than the first (the direct formulation stopped at a local minimum)"
    why = f"{below}; {bracket}"
    if best.success and best.mode == "min-torque":
        best.message = f"minimum time {best.tf:.3f} s ({why}); {best.message}"
        return best
    o = replace(opts, samples=S.grid(S.level), refine=opts.refine - S.level)
    # full budget, but stopped once it stalls: at the minimum time the feasible set is small, and without
    # convergence the search falls back on a converged trajectory below
    polish = solve_min_torque(
        S.client, S.bc, best.tf, options=o, x0=best._x, phase=S.phase, stall=opts.search_stall, extra_samples=S.extra
    )
    S.iters += polish.iterations
    if polish.success:
        polish.message = f"minimum time {polish.tf:.3f} s ({why}); {polish.message}"
        return polish
    if getattr(best, "mode", "") == "min-time-direct" and best.success:
        best.message = (
            f"minimum time {best.tf:.3f} s ({why}); the trajectory is the direct formulation's (the "
            f"minimum-torque solve at this duration did not converge: {polish.message}); {best.message}"
        )
        return best
    if S.best_converged is not None:
        out = S.best_converged
        out.success = True
        add_flag(out, NOT_PROVEN_MINIMAL)
        out.message = (
            f"shortest converged duration {out.tf:.3f} s, not proven minimal: a feasible trajectory exists "
            f"at {best.tf:.3f} s but its minimum-torque solve did not converge ({polish.message}); {why}; "
            f"{out.message}"
        )
        return out
    out = polish if polish._feasible else best
    out.success = False
    out.message = f"feasible at {out.tf:.3f} s ({why}), but the minimum-torque solve did not converge: {polish.message}"
    return out
