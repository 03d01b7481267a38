"""Polishing a generated cycle: the planner warm-started from the library's motion, on its neighbour's grid.

A cold plan spends most of its time getting near the optimum and discovering, one re-check failure at a
time, how fine a grid its limits need (the dig often 121 samples, the lift 61: each refinement is
another SLSQP run). A polish (:func:`polish_cycle`, ``MotionLibrary.query(..., polish=True)``) starts
from the generated motion (control points and duration) and on the coarsest optimisation grid the
nearest training plans of the library ended on (their uniform samples; with min-torque also the samples
the nearest added), with the refinements a cold plan would have had left from there (``refine`` less the
doublings already taken, so the finest grid is the cold plan's), and the screen of the planner's
warm-started refinements (:data:`~excavator_pin.planner.REFINE_SCREEN`: the start's active rows are
known; a row left out that ends active is re-solved with, and the dense re-check sees every row).
Per phase, by mode:

* **min-time-direct**: :func:`~excavator_pin.planner.solve_min_time_direct` from the generated start;
  the same solver and dense re-check as a cold plan, with the polish's stop: the objective changed by at
  most :data:`POLISH_RTOL` (1e-4) of itself since the last iterate or the start, at an iterate that
  holds every row of the optimisation grid to :data:`POLISH_ROW_TOL` (1e-4) of ``1 - margin`` (a cold
  plan: 1e-7 and 1e-6). Success is the dense re-check's, as in a cold plan.
* **min-torque**: :func:`~excavator_pin.planner.solve_min_torque` at the script's duration, likewise
  (the same stop; a cold plan's relative stop is :data:`~excavator_pin.screening.MIN_TORQUE_RTOL`,
  3e-6). 30 held-out tasks of a min-torque library (``bench_library.py --modes min-torque``): 4.0x
  faster than cold with the cold plan's stop, 7.2x with the polish's, the squared-torque objective
  +0.007 % of the cold plan's (median; +0.25 % at most, another local minimum either way).
* **min-time**: the direct formulation as above; min-time's line search below it
  (:func:`~excavator_pin.search.solve_min_time`, which proves a duration ``tf_tol`` shorter infeasible
  by failing solves from every start, the cold one included) costs as much as in a cold plan whatever
  the start, so by default it is not run: the phase is the direct formulation's result, its mode says
  ``min-time-direct`` and its message says that the line search was not run. Evidence against a shorter
  duration that is cheap: the phase's own trajectory and the library's nearest plans (their shapes on
  this task's end poses), each time-scaled to ``tf (1 - tf_tol)``, are checked like the line search
  checks a start; if one holds every limit there (with the margin), a shorter duration is feasible and
  the line search runs after all (bracketed by the polished result). ``search=True`` always runs it.
  :class:`~excavator_pin.library.MotionLibrary` starts a min-time polish from the library's
  min-time-direct plans where it holds them (their generated motion, grids and matrices; the shorter-
  duration check keeps the min-time plans' shapes): the direct formulation's own optima are its start.

**The curvature.** SLSQP's quasi-Newton (BFGS) matrix starts at the identity in a cold solve, so even from
a near-optimal start it spends 15-30 iterations per phase relearning the curvature. A library built since
the matrices were stored keeps each training plan's final matrix per phase (``hessians.npz``,
:mod:`~excavator_pin.libraryindex`); a polish starts SLSQP from the nearest plans' matrix
(:data:`HESSIAN_NEIGHBOURS`: 1 = the nearest, k = the mean of the k nearest, a positive definite matrix;
not for the phases in :data:`HESSIAN_SKIP`, the dig).
A direct polish raises the matrix's eigenvalues to at least :data:`POLISH_SCALE` (100), and starts from
100 I where it has no matrix (the dig; libraries without matrices): near an optimum, SLSQP's first steps
with the identity move tf by up to a second, and the dig then spent 15-80 iterations coming back.
The matrix changes the path only: the converged point satisfies the same optimality test, and the dense
re-check and the cold fallback are as before.

A phase whose polish fails (not converged within :data:`POLISH_MAXITER` of a cold solve's iteration
budget, or the dense re-check fails) is planned cold, exactly as
:func:`~excavator_pin.cycle.plan_cycle` plans it, and its message says so: a polished cycle succeeds
wherever a cold plan does, and reports success only on the planner's own verdict (converged, every
constraint on the grid ``dense_factor`` times denser than the one it optimised on), never on the
generated motion's. ``solve_time`` counts everything spent on the phase.

Units: SI (m, rad, s).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, replace

import numpy as np

from .cycle import CycleResult, hydraulics_record, phase_client
from .energy import cycle_energy
from .errors import ExcavatorPinError
from .planner import REFINE_SCREEN, solve_min_time, solve_min_time_direct, solve_min_torque
from .recheck import OPT_TOL, _finish
from .screening import blas_threads
from .soil import SoilModel
from .spline import BoundaryConditions
from .sqp import pack, unpack
from .transcription import _Problem

__all__ = [
    "HESSIAN_NEIGHBOURS",
    "HESSIAN_SKIP",
    "POLISH_MAXITER",
    "POLISH_ROW_TOL",
    "POLISH_SCALE",
    "PhaseStart",
    "blend_hessians",
    "floored",
    "polish_cycle",
    "polish_starts",
]


@dataclass
class PhaseStart:
    """Where the polish of one phase starts.

    Attributes:
        control_points: (n, na) the generated spline (rad, m); tf: its duration (s).
        samples: the uniform optimisation grid of the nearest training plan (None = the script's).
        added_samples: the normalised times (s in (0, 1)) that plan added (used by min-torque).
        neighbours: [(control points (n, na), tf)] of the nearest training plans on this task's end
            poses: the time-scaled starts of min-time's shorter-duration check.
        hessians: SLSQP's starting BFGS matrix by formulation ("min-time-direct", "min-torque"; packed),
            from the nearest training plans ({} = the identity).
        source: where the start comes from, for the messages (None: "the library's motion").
    """

    control_points: np.ndarray
    tf: float
    samples: int | None = None
    added_samples: np.ndarray | None = None
    neighbours: list | None = None
    hessians: dict | None = None
    source: str | None = None


#: the iteration budget of a direct polish, as a fraction of a cold solve's (``3 * maxiter`` for the direct
#: formulation): a polish that has not converged by then is planned cold
POLISH_MAXITER = 0.25

#: the relative stop of a polish's direct solves (``solve_min_time_direct(rtol=...)``; a cold plan's is
#: :data:`~excavator_pin.screening.DIRECT_RTOL`, 1e-7): a polish starts near its optimum, and SLSQP's last
#: iterations there move tf by less than 1e-4 of itself. 10 held-out tasks of ``bench_library``'s library
#: (min-time-direct, CPU): polish 2.5x faster than cold at 1e-7, 2.8x at 1e-5, 4.1x at 1e-4, 3.2x at 1e-3
#: (a looser stop sends more phases back for samples); the largest duration gap to the cold plan 0.162 % in
#: all four; the dense re-check decides success as ever
POLISH_RTOL = 1e-4
#: how far above the optimisation grid's limit ``1 - margin`` a row of a polish's direct solves may end
#: (the solvers' ``row_tol``; a cold plan's: 1e-6): a hundredth of the default margin, a
#: tenth of :data:`~excavator_pin.recheck.OPT_TOL` (the package's own "holds the grid's limit"); success is
#: still the dense re-check's (every limit to ``1 + RATIO_TOL`` on the 5x grid). At 1e-6 the polishes that
#: took 15-50 iterations spent most of them bringing rows from 1e-5 .. 1e-3 above the limit to 1e-6, tf
#: moving by less than 1e-4 of itself. 30 held-out tasks (min-time-direct, iteration sums dig / lift /
#: dump / return, polish CPU median, speed-up median, every polish a success): 1e-6: 351 / 194 / 30 / 206,
#: 0.080 s, 4.9x; 1e-5: 256 / 132 / 30 / 83, 0.066 s, 6.5x; 1e-4: 226 / 85 / 30 / 51, 0.057 s, 6.9x
#: (another 30 tasks: 6.5x); durations against the cold plan's: +0.003 .. +0.017 % where both reach the
#: same minimum (at 1e-6: +0.000 .. +0.009 %), the largest difference 0.37 % either way (another minimum
#: of the dig). The same tolerance for the stop and for screened-out rows: a screened-out row ending
#: between the two tolerances would send the run back for it
POLISH_ROW_TOL = 1e-4
#: the polish's stop, as the solvers take it (direct and min-torque alike): the relative stop, counted from the
#: start too (``rtol_from_start``: the dump's polish, whose generated start is at its optimum, ends after one
#: iteration instead of two; 30 held-out tasks: 60 -> 30 dump iterations, the other phases' sums 351 / 194 / 209
#: -> 349 / 194 / 206, polish CPU median 0.093 -> 0.080 s; the same durations), and the rows' tolerance
_POLISH_STOP = {"rtol": POLISH_RTOL, "rtol_from_start": True, "row_tol": POLISH_ROW_TOL}

#: how many of the nearest training plans' BFGS matrices a polish starts from (their mean; 1 = the nearest's)
HESSIAN_NEIGHBOURS = 1

#: phases polished from the identity all the same: the dig's training plans sit in several local minima
#: (the grade; several % apart from nearby starts), and a neighbour's matrix cost the dig's polish more
#: iterations than the identity as often as it saved (held-out medians, iterations: 21.5 / 24.5 and 28.5 /
#: 20 on the benchmark's 30 tasks per mode, 12 / 12 and 31.5 / 17.5 on two other sets); the lift and the
#: return take fewer with it (return 10 against 15)
HESSIAN_SKIP = ("dig",)

#: the smallest eigenvalue of the matrix a direct polish starts SLSQP from: the nearest plans' matrix with
#: its eigenvalues below this raised to it, and without one (the phases of :data:`HESSIAN_SKIP`, libraries
#: built without matrices) this multiple of the identity instead of the identity. SLSQP's first QP step
#: against the objective's unit gradient in tf then moves tf by about 1/POLISH_SCALE s (0.01 s, 0.5 % of a
#: 2 s dig) instead of a whole second, the size of the generated start's error, along directions the matrix
#: knows no curvature of, and the first iterates stay near the optimum the start is near. Measured on
#: ``bench_library``'s library, 30 held-out tasks, each phase polished alone (CPU sums, SLSQP iterations):
#: the dig from the identity 4.5 s / 545, 10 I 1.9 s / 337, 30 I 1.6 s / 325, 100 I 1.7 s / 365 (median
#: 5.5 against 15.5 iterations), 300 I 2.2 s / 432, 1000 I 1.7 s / 378; the lift from the nearest plan's
#: matrix 0.87 s, floored at 100 0.67 s (another 30 tasks: 0.97 and 0.72 s), the return 0.50 / 0.58 s and
#: 0.53 / 0.44 s, the dump unchanged (2 iterations); the same durations but for the 1e-4 relative stop
#: (the largest difference 0.04 %) and the digs that reach another local minimum either way
POLISH_SCALE = 100.0


def blend_hessians(packed: list) -> np.ndarray | None:
    """The mean of packed BFGS matrices of one size (positive definite, packed again); None if none given,
    the one itself if one."""
    packed = [np.asarray(h, float) for h in packed if h is not None]
    if not packed:
        return None
    packed = [h for h in packed if len(h) == len(packed[0])]
    if len(packed) == 1:
        return packed[0]
    n = round((math.sqrt(8 * len(packed[0]) + 1) - 1) / 2)
    try:
        return pack(sum(unpack(h, n) for h in packed) / len(packed))
    except np.linalg.LinAlgError:  # round-off broke definiteness: the nearest's alone
        return packed[0]


def polish_starts(
    g,
    p: np.ndarray,
    ends: list,
    generated,
    entries: dict,
    k: int = 3,
    finest: bool = False,
    matrices=None,
    k_hessian: int | None = None,
) -> list[PhaseStart]:
    """Per phase, the polish's start: the generated phase, the coarsest grid of the ``k`` nearest training
    plans (uniform samples, from the index entries; the script's grid for libraries built before they were
    recorded), the samples the nearest added, and those plans' shapes on these end poses.

    Args:
        g: the group's :class:`~excavator_pin.libraryfit.GroupFit`; p: the task's parameters (its axes);
        ends: per phase (start, end) poses; generated: the generated :class:`~excavator_pin.cycle.CycleResult`;
        entries: the library's index entries by task key.
        finest: the finest of the k grids instead (what the dense query re-check uses); without
            ``generated.phases``, PhaseStarts of the grids alone (no control points).
        matrices: ``matrices(key) -> {(phase, formulation): packed BFGS matrix}`` of a training plan
            (:func:`~excavator_pin.libraryindex.read_hessians`); None = no matrices (the identity).
        k_hessian: how many nearest plans' matrices are averaged (default :data:`HESSIAN_NEIGHBOURS`).
    """
    near = g.nearest(p, k)
    kh = HESSIAN_NEIGHBOURS if k_hessian is None else k_hessian
    mats = [matrices(g.keys[int(i)]) for i in near[:kh]] if matrices is not None and kh > 0 and ends else []
    shapes = [g.training(int(i), ends) for i in near]
    plans = [entries.get(g.keys[int(i)], {}).get("phases") or [] for i in near]
    out = []
    for j in range(len(ends)):
        ph = generated.phases[j] if j < len(generated.phases) else None
        recs = [q[j] if j < len(q) else {} for q in plans]
        grids = [r["samples"] for r in recs if r.get("samples")]
        added = recs[0].get("added_samples") if recs else None
        name = ph.phase if ph is not None else (recs[0].get("phase") if recs else None)
        kinds = {kind for m in mats for (q, kind) in m if q == name} if name not in HESSIAN_SKIP else set()
        hess = {kind: blend_hessians([m.get((name, kind)) for m in mats]) for kind in sorted(kinds)}
        out.append(
            PhaseStart(
                ph.control_points if ph is not None else None,
                ph.tf if ph is not None else math.nan,
                (max(grids) if finest else min(grids)) if grids else None,
                np.asarray(added or [], float),
                [s[j] for s in shapes],
                {kind: h for kind, h in hess.items() if h is not None},
            )
        )
    return out


def floored(packed: np.ndarray | None, n: int, floor: float) -> np.ndarray:
    """A packed (n, n) BFGS matrix (:func:`~excavator_pin.sqp.pack`) with its eigenvalues below ``floor`` raised
    to it (positive definite, packed again); ``floor`` times the identity for None."""
    if packed is None:
        return pack(floor * np.eye(n))
    w, V = np.linalg.eigh(unpack(np.asarray(packed, float), n))
    return pack((V * np.maximum(w, floor)) @ V.T)


class _NotSolved:
    success = False
    message = "time-scaled start, not optimised"


def _grid(opts, samples: int | None):
    """The options of a polish on ``samples`` uniform samples (the refinements left as a cold plan's),
    with the screen of a warm-started refinement (:data:`~excavator_pin.planner.REFINE_SCREEN`)."""
    opts = replace(opts, screen=max(opts.screen, min(REFINE_SCREEN, 0.9 * (1.0 - opts.margin))))
    if not samples or samples <= opts.samples:
        return opts
    level = max(0, round(math.log2((samples - 1) / (opts.samples - 1))))
    level = min(level, opts.refine)  # never finer than a cold plan could get
    return replace(opts, samples=(opts.samples - 1) * 2**level + 1, refine=opts.refine - level)


def _shorter_feasible(client, bc, opts, r, starts, phase: str) -> float | None:
    """The first time-scaled start that holds every limit (with the margin) at tf (1 - tf_tol), else None.

    A start the machine cannot follow at all (a neighbour's shape on this task's end poses can take an
    actuator past its range: the evaluation raises) is no evidence of a shorter duration and is passed over.
    """
    tf = r.tf * (1.0 - opts.tf_tol)
    prob = _Problem(client, bc, opts, opts.samples)
    for C in starts:
        x = np.asarray(C, float)[3:-3].reshape(-1)
        try:
            # the search's test (recheck._finish: _holds_margin), its cheap half first: the optimisation grid's
            # rows within the margin; only a start that passes it is evaluated on the dense grid
            ratio = prob.evaluate(x, tf, derivatives=False)["ratio"]
            if not (
                np.all(np.isfinite(ratio)) and float(np.max(ratio, initial=-math.inf)) <= 1.0 - opts.margin + OPT_TOL
            ):
                continue
            if _finish(prob, x, tf, _NotSolved, "min-torque", phase, time.perf_counter(), 0)._holds_margin:
                return tf
        except ExcavatorPinError:  # e.g. LoopClosureError: a stroke out of its range at a sample
            continue
    return None


def _cold(mode: str, client, bc, spec, opts, guess, labels):
    """The phase as :func:`~excavator_pin.cycle.plan_cycle` plans it from the script (cold)."""
    if mode == "min-torque":
        return solve_min_torque(client, bc, spec.tf, options=opts, guess=guess, **labels)
    if mode == "min-time-direct":
        return solve_min_time_direct(client, bc, spec.tf, options=opts, guess=guess, **labels)
    return solve_min_time(client, bc, spec.tf, options=opts, guess=guess, **labels)


_FROM_TORQUE = ", SLSQP started from the nearest plans' BFGS matrix"
_FROM = f", SLSQP started from the nearest plans' BFGS matrix (its eigenvalues at least {POLISH_SCALE:g})"


def _polish_phase(mode: str, client, bc, spec, opts, guess, labels, start: PhaseStart, search: bool):
    """One phase's polish: (result, what was solved); ``guess()`` the cold start's path (via poses) or None."""
    o = _grid(opts, start.samples)
    x0 = np.asarray(start.control_points, float)[3:-3].reshape(-1)
    source = start.source or "the library's motion"
    where = f"from {source} on the nearest plans' {o.samples}-sample grid"
    if mode == "min-torque":
        # the nearest plans' matrix as stored (not floored: the objective J has another scale than tf, and
        # floors of 1 and 10 gave 4.1x and 4.3x against 4.0x), the polish's stop as for the direct solves
        h = (start.hessians or {}).get("min-torque")
        r = solve_min_torque(
            client,
            bc,
            spec.tf,
            options=o,
            x0=x0,
            extra_samples=start.added_samples,
            hessian=h,
            **_POLISH_STOP,
            **labels,
        )
        return r, f"min-torque {where}{_FROM_TORQUE if h is not None else ', SLSQP started from the identity'}"
    # a polish that wanders (SLSQP restarts its matrix at the identity; the dig at a binding grade has needed
    # 140 iterations from a start 1.5 % long) is cut short and the phase planned cold instead
    o = replace(o, maxiter=max(1, round(POLISH_MAXITER * opts.maxiter)))
    h = (start.hessians or {}).get("min-time-direct")
    where += _FROM if h is not None else f", SLSQP started from {POLISH_SCALE:g} I"
    h = floored(h, x0.size + 1, POLISH_SCALE)
    r = solve_min_time_direct(
        client,
        bc,
        start.tf,
        options=o,
        x0=x0,
        hessian=h,
        **_POLISH_STOP,
        **labels,
    )
    o = replace(o, maxiter=opts.maxiter)
    if mode == "min-time-direct":
        return r, f"min-time-direct {where}"
    why = None
    if search:
        why = "asked for (search=True)"
    elif not r.success:
        why = "the direct formulation's polish failed"
    else:
        shapes = [r.control_points, *(C for C, _ in start.neighbours or [])]
        shorter = _shorter_feasible(client, bc, o, r, shapes, spec.name)
        if shorter is not None:
            why = f"a time-scaled start holds every limit at {shorter:.3f} s"
    if why is None:
        r.message = (
            f"polished by the direct formulation (min-time's line search below it not run; neither its own "
            f"trajectory nor the {len(start.neighbours or [])} nearest library plans, time-scaled to "
            f"{r.tf * (1 - o.tf_tol):.3f} s, hold every limit there); {r.message}"
        )
        return r, f"min-time-direct {where} (line search not run)"
    # the line search as a cold plan runs it (its screen, its starts incl. the cold one), on the polish's grid
    s = solve_min_time(client, bc, start.tf, options=replace(o, screen=opts.screen), guess=guess(), direct=r, **labels)
    s.solve_time += r.solve_time
    s.iterations += r.iterations
    return s, f"min-time: line search bracketed by the direct formulation {where} ({why})"


def polish_cycle(
    model, script, mode: str, starts: list[PhaseStart], *, search: bool = False, full_script=None
) -> CycleResult:
    """Plan the cycle of ``script`` warm-started from ``starts`` (one per phase; see the module docstring).

    Args:
        model: the excavator; script: the task's :class:`~excavator_pin.script.MotionScript` (with its
            via poses: a phase planned cold starts from them).
        mode: "min-time-direct", "min-time" or "min-torque".
        starts: the generated phases and their neighbours' grids.
        search: with min-time, always run the line search below the polished duration.
        full_script: ``full_script()`` -> the task's script with its via poses, where ``script`` was built
            without them (:meth:`~excavator_pin.librarytask.TaskScripts.fast`): called only if a cold start
            needs them (a phase planned cold, min-time's line search); None = ``script`` has them.

    Returns:
        A :class:`~excavator_pin.cycle.CycleResult` as :func:`~excavator_pin.cycle.plan_cycle` returns it
        (energy and hydraulics included); its ``mode`` is "min-time-direct" when every phase is the direct
        formulation's. ``provenance["polish"]`` is filled by the caller; ``result._polish`` lists, per
        phase, what was solved.

    Raises:
        ExcavatorPinError: an unknown mode, or ``starts`` not one per phase.
    """
    if mode not in ("min-time-direct", "min-time", "min-torque"):
        raise ExcavatorPinError(f"polish: mode must be min-time-direct, min-time or min-torque, got {mode!r}")
    if len(starts) != len(script.phases):
        raise ExcavatorPinError(f"polish: expected {len(script.phases)} phase starts, got {len(starts)}")
    with blas_threads(script.options.blas_threads):  # as plan_cycle: the whole cycle, between the solves too
        return _polish_loaded(model, script, mode, starts, search, full_script)


def _polish_loaded(model, script, mode: str, starts: list[PhaseStart], search: bool, full_script) -> CycleResult:
    """:func:`polish_cycle` after its checks (its arguments as there)."""
    full = [] if full_script is not None else [script]

    def guess_of(k: int):
        """The cold start's path of phase k (its via poses, from the full script), None without via poses."""
        if not full:
            full.append(full_script())
        return full[0].phases[k].guess()

    opts = script.options
    soil_model = SoilModel.for_bucket(script.soil, script.terrain, model.bucket)
    results, solved, payload, client = [], [], 0.0, None
    for k, (spec, start) in enumerate(zip(script.phases, starts)):
        client = phase_client(
            model, spec.name, script, spec.start, spec.end, payload=payload, soil_model=soil_model, limits=spec.limits
        )
        bc = BoundaryConditions(spec.start, spec.end)
        guess = functools.partial(guess_of, k)
        labels = {
            "phase": spec.name,
            "start_label": getattr(spec, "start_label", "") or None,
            "end_label": getattr(spec, "end_label", "") or None,
        }
        try:
            r, what = _polish_phase(mode, client, bc, spec, opts, guess, labels, start, search)
            if not r.success:  # planned cold, as plan_cycle does: the polish never fails where that succeeds
                c = _cold(mode, client, bc, spec, opts, guess(), labels)
                c.message = f"planned cold (the polish failed: {r.message}); {c.message}"
                c.solve_time += r.solve_time
                c.iterations += r.iterations
                r, what = c, f"{mode} cold (the polish {what} failed)"
        except ExcavatorPinError as exc:
            raise ExcavatorPinError(f"phase {spec.name!r}: {exc}") from None
        results.append(r)
        solved.append({"phase": spec.name, "solved": what, "mode": r.mode, "success": bool(r.success)})
        if spec.name == "dig":
            payload = min(r.swept_volume, model.bucket.capacity) * script.soil.gamma
    modes = {r.mode for r in results}
    out_mode = "min-time-direct" if modes == {"min-time-direct"} else mode
    result = CycleResult(out_mode, results, "", script.truck, script.terrain.to_dict())
    result.warnings = list(getattr(script, "warnings", ()))
    result.energy = cycle_energy(model, result).to_dict()
    result.hydraulics = hydraulics_record(client, script)
    result._polish = solved
    return result
