"""Minimum-torque and minimum-time trajectory optimisation (paper eq. 26-29).

The trajectory of each phase is a clamped B-spline (:mod:`excavator_pin.spline`)
whose free control points are the decision variables, kept inside the
position bounds (so every sample is, by the convex-hull property).

Minimum torque, fixed duration tf (eq. 26-27)::

    J = integral_0^tf || tau_a(t) / tau_max ||^2 dt
      ~ tf * sum_m w_m || tau_a(s_m tf) / tau_max ||^2

on a uniform grid of M samples of s = t / tf with Simpson weights w_m (sum 1;
trapezoidal weights when M is even). The paper's Table-5 figure is the
average ``J / tf``. Solved by SciPy SLSQP with analytic gradients of the
objective and of every constraint (chain rule through the dynamics
derivatives and the linear spline maps, :mod:`excavator_pin.transcription`);
no finite differences. SLSQP sees only the constraint rows near their limits
(screening, re-solved if a row left out becomes active) and BLAS runs on one
thread during a solve (``PlannerOptions.blas_threads``).

Minimum time (eq. 28-29): the direct formulation here, with tf as a decision
variable (objective tf + eps * J/tf), and the paper's line search on tf
around the minimum-torque problem in :mod:`excavator_pin.search`
(:func:`solve_min_time`, also importable from here), bracketed by the direct
result.

Honesty (:mod:`excavator_pin.recheck`): a solve reports success only if
SLSQP converged *and* every constraint ratio is <= 1 + 1e-3 when re-evaluated
on a grid five times denser than the optimisation grid; otherwise the message
names the constraint and the time where it is violated.

Between the samples: rows that are a fixed linear combination of the rates
(flows, swing speed) are imposed on the refined control points of the rate
spline, which bound the curve at every time (``PlannerOptions.rate_hull``).
A converged solve that still fails the re-check is repeated, warm-started,
with samples added where the re-check grid exceeded a limit
(``add_samples``), then on grids with twice the intervals (``refine``).
"""

from __future__ import annotations

import functools
import logging
import math
import numbers
import time
from dataclasses import dataclass, fields, replace

import numpy as np

from .errors import ExcavatorPinError
from .problem import PlanningClient
from .recheck import (  # noqa: F401 (RATIO_TOL: re-exported)
    NOT_A_MINIMUM,
    OPT_TOL,
    RATIO_TOL,
    PhaseResult,
    _finish,
    _precheck,
    add_flag,
)
from .screening import DIRECT_RTOL, MIN_TORQUE_RTOL
from .spline import BoundaryConditions
from .transcription import _initial_x, _Problem, blas_threads, run_slsqp

# solve_min_time (excavator_pin.search) is importable from here too
__all__ = ["PhaseResult", "PlannerOptions", "solve_min_time_direct", "solve_min_torque"]

log = logging.getLogger(__name__)

#: the screen of a solve on a refined grid, warm-started from the converged coarse solution (the lift of
#: the default cycle: 0.10-0.12 s -> 0.086 s CPU with the same iterations and objective)
REFINE_SCREEN = 0.8
#: a solve repeated on a grid with samples added (or refined) starts SLSQP from the BFGS matrix the
#: converged solve ended with, not the identity (:mod:`excavator_pin.sqp`): over the 13 scripts of the
#: default and benchmarks/scenarios (circuit hydraulics, 52 phases) 12 % fewer SLSQP iterations for the
#: minimum-torque solves (2,346 -> 2,066; objectives within 2e-4, mean -5e-6) and the same durations
#: (to 2e-9) for the direct formulation
WARM_RESOLVE = True
#: a min-time bracketing step whose unconverged iterate exceeds no limit by more than this
#: fraction gets the rest of the full iteration budget
_NEAR_FEASIBLE = 0.01


def __getattr__(name: str):
    # solve_min_time lives in excavator_pin.search (which imports this module); re-exported here lazily
    if name == "solve_min_time":
        from .search import solve_min_time

        return solve_min_time
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass(frozen=True)
class PlannerOptions:
    """Options of the optimiser.

    Attributes:
        control_points: control points per actuated coordinate.
        degree: spline degree (>= 5).
        samples: optimisation grid size M.
        dense_factor: the re-check grid has ``dense_factor * (M - 1) + 1`` samples.
        maxiter: SLSQP iteration limit.
        ftol: SLSQP tolerance.
        tf_tol: relative tolerance of the minimum-time search on tf.
        search_maxiter: SLSQP iteration budget of each warm-started solve inside
            the minimum-time search (see :func:`solve_min_time`).
        search_stall: a solve inside the minimum-time search stops, as failed
            at that duration, once its largest constraint violation has not
            fallen by 1 % in this many iterations (0 = never).
        time_weight: eps of the direct minimum-time objective tf + eps * J / tf.
        margin: the optimisation grid asks ratio <= 1 - margin, so that the
            solution also holds between the samples (the dense re-check still
            decides success at 1 + 1e-3); not for the rate rows on the hull
            (``rate_hull``), which hold everywhere.
        refine: how many times a solve that converged on its grid but fails the
            dense re-check (a limit exceeded between samples, typical with many
            control points) is repeated on a grid with twice the intervals,
            warm-started; the re-check grid grows with it.
        add_samples: before that, how many times such a solve is repeated,
            warm-started, with samples added at the peaks where the re-check
            grid exceeded a limit (constraints only; the objective and the
            re-check grid stay those of the uniform grid); 0 = refine at once.
        screen: constraint rows whose ratio is below this at the start of an
            SLSQP run are left out of it (re-solved with them if one ends above
            1 - margin; the dense re-check always sees every row); ``-inf``
            passes every row.
        rate_hull: constraints that are a fixed linear combination of the
            rates (flows, swing speed) are imposed, at their limit and without
            the margin, on the control points of the rate spline with each knot
            interval cut into this many pieces (fewer with many control points:
            about 40 in all at most, ``transcription.HULL_MAX_PIECES``); their
            convex hull bounds the curve at every time, so these rows cannot
            fail the dense re-check (:mod:`excavator_pin.transcription`);
            0 = on the samples with the margin, like the other rows.
        blas_threads: BLAS threads while a solver runs (restored afterwards);
            1 because the small dense algebra of these solves runs slower
            with threads (the min-time cycle 3.1x slower with 2 threads on an
            idle 2-core machine, 4.6x with other jobs running;
            ``benchmarks/bench_planner.py``); 0 leaves the process setting alone.
    """

    control_points: int = 8
    degree: int = 5
    samples: int = 31
    dense_factor: int = 5
    maxiter: int = 100
    ftol: float = 1e-7
    tf_tol: float = 0.01
    search_maxiter: int = 40
    search_stall: int = 8
    time_weight: float = 0.01
    margin: float = 0.01
    refine: int = 2
    add_samples: int = 2
    screen: float = 0.3
    rate_hull: int = 8
    blas_threads: int = 1

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            want_int = f.type in ("int", int)
            if isinstance(v, bool) or not isinstance(v, numbers.Integral if want_int else numbers.Real):
                kind = "a whole number" if want_int else "a number"
                raise ExcavatorPinError(f"planner option {f.name} = {v!r}: expected {kind}")
            object.__setattr__(self, f.name, int(v) if want_int else float(v))
        checks = {
            "control_points": self.control_points >= 7,
            "degree": self.degree >= 5,
            "samples": self.samples >= 3,
            "dense_factor": self.dense_factor >= 2,
            "maxiter": self.maxiter >= 1,
            "search_maxiter": self.search_maxiter >= 1,
            "search_stall": self.search_stall >= 0,
            "ftol": math.isfinite(self.ftol) and self.ftol > 0,
            "tf_tol": math.isfinite(self.tf_tol) and 0 < self.tf_tol < 0.5,
            "time_weight": math.isfinite(self.time_weight) and self.time_weight >= 0,
            "margin": math.isfinite(self.margin) and 0 <= self.margin < 0.5,
            "refine": 0 <= self.refine <= 5,
            "add_samples": 0 <= self.add_samples <= 5,
            "screen": not math.isnan(self.screen) and self.screen < 1.0 - self.margin,
            "rate_hull": 0 <= self.rate_hull <= 64,
            "blas_threads": self.blas_threads >= 0,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ExcavatorPinError(
                f"planner options out of range: {', '.join(f'{k}={getattr(self, k)!r}' for k in bad)} "
                "(control_points >= 7, degree >= 5, samples >= 3, dense_factor >= 2, positive iteration counts "
                "and tolerances, 0 < tf_tol < 0.5, 0 <= margin < 0.5, 0 <= refine <= 5, 0 <= add_samples <= 5, "
                "screen < 1 - margin (-inf: no screening), 0 <= rate_hull <= 64, blas_threads >= 0)"
            )


def _slsqp_min_torque(
    prob: _Problem,
    x: np.ndarray,
    tf: float,
    opts: PlannerOptions,
    phase: str,
    stall: int = 0,
    hessian=None,
    rtol: float | None = None,
    from_start: bool = False,
    row_tol: float | None = None,
):
    """One (screened) SLSQP run of the minimum-torque problem on the grid of ``prob``; ``rtol`` (None =
    :data:`~excavator_pin.screening.MIN_TORQUE_RTOL`), ``from_start``, ``row_tol``: see
    :func:`~excavator_pin.screening.run_slsqp`."""
    return run_slsqp(
        prob,
        x,
        lambda z: (z, tf),
        lambda e: e["J"],
        lambda e: e["dJ"],
        lambda e: e["dratio"],
        bounds=prob.bounds(),
        maxiter=opts.maxiter,
        ftol=opts.ftol,
        phase=phase,
        stall=stall,
        hessian=hessian,
        rtol=MIN_TORQUE_RTOL if rtol is None else rtol,
        from_start=from_start,
        row_tol=row_tol,
    )


def _solve_refining(prob: _Problem, z: np.ndarray, run, finish, what: str, add_first: bool = True, hessian=None):
    """Solve on ``prob``'s grid; while a converged solve fails the dense re-check, refine and re-solve.

    First, at most ``opts.add_samples`` times, samples are added at the peaks
    where the re-check grid exceeded a limit (:func:`~excavator_pin.recheck._hot_times`);
    then each refinement doubles the uniform grid's intervals (keeping the
    added samples), at most ``opts.refine`` times. With ``add_first = False``
    the other way round: the doublings first, then the added samples. Every
    repeat warm-starts from the last solution.

    Args:
        run: ``run(prob, z, hessian) -> SciPy result`` (one SLSQP run; ``hessian``: the BFGS matrix
            to start from, None = the identity, see :data:`WARM_RESOLVE`).
        finish: ``finish(prob, res, iterations) -> PhaseResult`` (the dense re-check).
        what: label for the log.
        hessian: the BFGS matrix (packed, :func:`excavator_pin.sqp.pack`) the first run starts from;
            None = the identity (the default: unchanged bit for bit).

    Returns:
        ``(result, res)``: the last :class:`PhaseResult` (``_samples`` set; ``_hessian``: the last run's
        BFGS matrix, None where SciPy's own driver ran) and SciPy result.
    """
    opts = prob.opts
    iterations, level, added = 0, 0, 0
    # warm-started from a converged solution, whose active rows are known: a tighter screen
    fine = replace(opts, screen=max(opts.screen, min(REFINE_SCREEN, 0.9 * (1.0 - opts.margin))))
    while True:
        res = run(prob, z, hessian)
        iterations += res.nit
        out = finish(prob, res, iterations)
        if out.success or not res.success:
            break
        # converged on the grid, violated between its samples: add samples there, or refine the grid
        hot = out._hot
        can_add = added < opts.add_samples and hot.size > 0
        if can_add and (add_first or level >= opts.refine):
            added += 1
            log.info("%s: %s; adding %d samples", what, out.message, hot.size)
            prob = _Problem(
                prob.client, prob.bc, fine, prob.M_uniform, np.concatenate([prob.extra, hot]), prob.objective
            )
        elif level < opts.refine:
            level += 1
            log.info("%s: %s; refining to %d samples", what, out.message, 2 * prob.M_uniform - 1)
            prob = _Problem(prob.client, prob.bc, fine, 2 * prob.M_uniform - 1, prob.extra, prob.objective)
        else:
            break
        z = res.x
        hessian = res.hessian if WARM_RESOLVE else None
    if prob.extra.size:
        out.message += f" ({prob.extra.size} samples added where the re-check grid exceeded a limit)"
    if prob.M_uniform > opts.samples:
        out.message += f" (optimisation grid refined to {prob.M_uniform} samples)"
    out._samples = prob.M_uniform
    out.added_samples = prob.extra.copy()
    out._hessian = getattr(res, "hessian", None)
    return out, res


def with_blas_threads(fn):
    """Run a solver (keyword ``options``) with ``options.blas_threads`` BLAS threads (restored afterwards)."""

    @functools.wraps(fn)
    def wrapper(*args, options: PlannerOptions | None = None, **kw):
        opts = options or PlannerOptions()
        with blas_threads(opts.blas_threads):
            return fn(*args, options=opts, **kw)

    return wrapper


def _check_stop(rtol: float | None, row_tol: float | None) -> None:
    """Refuse a relative stop outside [0, 1) and a row tolerance outside [0, OPT_TOL]."""
    if rtol is not None and not (0.0 <= rtol < 1.0):
        raise ExcavatorPinError(f"rtol = {rtol!r}: expected a relative tolerance in [0, 1)")
    if row_tol is not None and not (0.0 <= row_tol <= OPT_TOL):
        raise ExcavatorPinError(f"row_tol = {row_tol!r}: expected a tolerance in [0, {OPT_TOL:g}] (OPT_TOL)")


@with_blas_threads
def solve_min_torque(
    client: PlanningClient,
    bc: BoundaryConditions,
    tf: float,
    *,
    options: PlannerOptions | None = None,
    guess: np.ndarray | None = None,
    x0: np.ndarray | None = None,
    phase: str = "motion",
    start_label: str | None = None,
    end_label: str | None = None,
    stall: int = 0,
    extra_samples: np.ndarray | None = None,
    objective=None,
    hessian: np.ndarray | None = None,
    rtol: float | None = None,
    rtol_from_start: bool = False,
    row_tol: float | None = None,
) -> PhaseResult:
    """Minimum-torque trajectory for a fixed duration.

    Args:
        client: the machine (see :class:`~excavator_pin.problem.PlanningClient`).
        bc: boundary conditions (positions, velocities, accelerations at the ends).
        tf: duration (s).
        options: optimiser options.
        guess: optional (M', na) initial path (e.g. through via points).
        x0: optional initial free control points (warm start), flattened.
        phase: name recorded in the result.
        start_label, end_label: how messages name the start and end poses, so
            that the user knows what to edit (e.g. ``"[dig] end (= [lift]
            start)"``); default "the start pose" / "the end pose".
        stall: stop SLSQP (as failed) once its largest constraint violation has
            not fallen by 1 % in this many iterations; 0 = never (the min-time
            search passes ``options.search_stall``: it only needs to know
            whether a duration is feasible).
        extra_samples: normalised times s in (0, 1) added to the optimisation
            grid from the start (constraints only), e.g. those another solve
            of the same phase added (``PhaseResult.added_samples``).
        objective: another objective than the squared torque, the
            transcription's hook (:class:`~excavator_pin.transcription._Problem`;
            e.g. :class:`~excavator_pin.energyobjective.EngineEnergyObjective`);
            the result's ``objective`` stays the squared-torque integral.
        hessian: SLSQP's BFGS matrix to start from (packed n (n + 1) / 2 vector of the n free
            control-point coordinates, e.g. another solve's ``PhaseResult._hessian``); None = the
            identity (unchanged). A matrix of another size is ignored (:func:`excavator_pin.sqp.slsqp`).
        rtol: the SLSQP runs' relative stop (None = :data:`~excavator_pin.screening.MIN_TORQUE_RTOL`);
        rtol_from_start: the step from a run's start counts as a change of the objective too (a warm
            start's polish);
        row_tol: how far above ``1 - margin`` a row of the optimisation grid may end (None = 1e-6, at
            most :data:`~excavator_pin.recheck.OPT_TOL`); see :func:`~excavator_pin.screening.run_slsqp`.
            The dense re-check decides success whatever these are.

    Returns:
        A :class:`PhaseResult`; ``success`` is False with a message when SLSQP
        fails or a constraint is violated on the dense grid.
    """
    _check_stop(rtol, row_tol)
    opts = options or PlannerOptions()
    t0 = time.perf_counter()
    failed = _precheck(client, bc, tf, opts, guess, phase, "min-torque", t0, (start_label, end_label))
    if failed is not None:
        return failed
    prob = _Problem(client, bc, opts, opts.samples, extra_samples, objective)
    x = np.asarray(x0, float).copy() if x0 is not None else _initial_x(prob, tf, guess)
    out, res = _solve_refining(
        prob,
        x,
        lambda p, x, h=None: _slsqp_min_torque(p, x, tf, opts, phase, stall, h, rtol, rtol_from_start, row_tol),
        lambda p, res, it: _finish(p, res.x, tf, res, "min-torque", phase, t0, it),
        f"{phase} min-torque tf={tf:.3f} s",
        hessian=hessian,
    )
    out._x = res.x  # warm start for a following solve
    log.info(
        "%s min-torque tf=%.3f s: J=%.5g, %s (%d it, %.2f s)",
        phase,
        tf,
        out.objective,
        out.message,
        res.nit,
        out.solve_time,
    )
    return out


def _slsqp_direct(
    prob: _Problem,
    z0: np.ndarray,
    tf_guess: float,
    opts: PlannerOptions,
    phase: str = "motion",
    hessian=None,
    rtol: float | None = None,
    from_start: bool = False,
    row_tol: float | None = None,
):
    """One (screened) SLSQP run of the direct minimum-time problem (z = free control points and tf);
    ``rtol``: its relative stop (None = :data:`~excavator_pin.screening.DIRECT_RTOL`); ``from_start``,
    ``row_tol``: see :func:`~excavator_pin.screening.run_slsqp`."""
    eps = opts.time_weight

    def grad(e):
        tf = e["key"][1]
        return np.concatenate([eps * e["dJ"] / tf, [1.0 + eps * (e["dJ_dtf"] / tf - e["J"] / tf**2)]])

    return run_slsqp(
        prob,
        z0,
        lambda z: (z[:-1], z[-1]),
        lambda e: e["key"][1] + eps * e["J"] / e["key"][1],
        grad,
        lambda e: np.column_stack([e["dratio"], e["dratio_dtf"]]),
        bounds=[*prob.bounds(), (0.05 * tf_guess, 20.0 * tf_guess)],
        maxiter=3 * opts.maxiter,
        ftol=opts.ftol * 1e-2,
        phase=phase,
        hessian=hessian,
        rtol=DIRECT_RTOL if rtol is None else rtol,
        from_start=from_start,
        row_tol=row_tol,
    )


@with_blas_threads
def solve_min_time_direct(
    client: PlanningClient,
    bc: BoundaryConditions,
    tf_guess: float,
    *,
    options: PlannerOptions | None = None,
    guess: np.ndarray | None = None,
    x0: np.ndarray | None = None,
    phase: str = "motion",
    start_label: str | None = None,
    end_label: str | None = None,
    hessian: np.ndarray | None = None,
    rtol: float | None = None,
    rtol_from_start: bool = False,
    row_tol: float | None = None,
) -> PhaseResult:
    """Minimum time with tf as a decision variable (beyond the paper).

    Minimises ``tf + eps * J / tf`` (eps = ``options.time_weight``) over the
    free control points and tf, subject to the same constraints, with analytic
    gradients including d/d tf (time scaling of velocities and accelerations).
    Requires zero boundary velocities and accelerations (the fixed control
    points then do not depend on tf). ``start_label`` / ``end_label`` name
    the end poses in messages (see :func:`solve_min_torque`).

    A re-check failure first doubles the grid (``refine``) and adds samples
    only after that (``add_samples``): its durations bracket the minimum-time
    search, and with samples added first they came out up to 0.04 % longer
    (the circuit hydraulics' lift), while doubling alone left the circuit's
    dig of ``benchmarks/scenarios/s12_slope_down_front.toml`` failed at 121
    samples (``benchmarks/bench_planner.py``). ``hessian``: SLSQP's BFGS matrix to start from (packed,
    over the free control points and tf, e.g. another direct solve's ``PhaseResult._hessian``); None =
    the identity (unchanged). ``rtol``: the SLSQP runs' relative stop (a run also ends at an iterate that
    holds every row once the objective changed by at most ``rtol`` of itself; None =
    :data:`~excavator_pin.screening.DIRECT_RTOL`); the dense re-check decides success either way.
    ``rtol_from_start``: the step from a run's start counts as a change of the objective too, so a run from
    a start at its optimum can end after one iteration (a warm start's polish; False = at least two).
    ``row_tol``: how far above ``1 - margin`` a row of the optimisation grid may end (None = 1e-6; see
    :func:`~excavator_pin.screening.run_slsqp`); the dense re-check's ``1 + RATIO_TOL`` decides success.
    """
    _check_stop(rtol, row_tol)
    opts = options or PlannerOptions()
    for v in (bc.v0, bc.v1, bc.a0, bc.a1):
        if v is not None and np.any(np.asarray(v) != 0):
            raise ExcavatorPinError(
                "the direct minimum-time formulation needs zero boundary velocities and accelerations"
            )
    t0 = time.perf_counter()
    failed = _precheck(client, bc, tf_guess, opts, guess, phase, "min-time-direct", t0, (start_label, end_label))
    if failed is not None:
        return failed
    prob = _Problem(client, bc, opts, opts.samples)
    x = np.asarray(x0, float).copy() if x0 is not None else _initial_x(prob, tf_guess, guess)
    out, res = _solve_refining(
        prob,
        np.concatenate([x, [tf_guess]]),
        lambda p, z, h=None: _slsqp_direct(p, z, tf_guess, opts, phase, h, rtol, rtol_from_start, row_tol),
        lambda p, res, it: _finish(p, res.x[:-1], res.x[-1], res, "min-time-direct", phase, t0, it),
        f"{phase} min-time-direct",
        add_first=False,
        hessian=hessian,
    )
    if out.success and not out.active_constraints:
        out.success = False
        add_flag(out, NOT_A_MINIMUM)
        out.message = f"not a minimum time: no limit is active at {out.tf:.3f} s; {out.message}"
    out._x = res.x[:-1]
    return out
