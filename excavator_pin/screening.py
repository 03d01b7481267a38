"""Screened SLSQP runs of a discretised planning problem, the relative stop, and the BLAS thread limit.

Constraint screening (:func:`run_slsqp`): SLSQP's least-squares subproblem
costs grow with the number of constraint rows m (2,000 to 7,900 per phase
here), most of which are far from their limits (e.g. 15 of the 16 sign
combinations of the total pump flow at a sample). A run passes SLSQP only
the rows whose ratio is at least ``screen`` at its start (plus every global
row and the largest one). As soon as an accepted iterate breaks a row that
was left out, the run stops; the rows now above ``screen`` and the broken
ones are added and the run goes on from the last iterate that held them,
within the same iteration budget. A screened solve that still fails is run
once more on every row from its start, and the better of the two is kept
(not inside the min-time search, whose failing solves are expected). The
dense re-check of :mod:`excavator_pin.planner` never sees the screening: it
re-evaluates every constraint on its own grid.

Rows between the samples (:mod:`excavator_pin.offgrid`) off a sharp feature
of their constraint (the evaluation's ``smooth`` mask: the truck rows over the
box or away from it, where the samples' rows hold the smooth curve) start out
of a run whatever their value (:data:`BETWEEN_SHARP_ONLY`) and enter it like
any other screened-out row once one breaks its limit: the default dump passes
317 rows to SLSQP instead of 455.

Relative stop (``rtol`` > 0): SLSQP's own test is absolute (the objective
changed by less than ``ftol`` between iterates, with the constraints held to
it); with the circuit hydraulics' nonlinear rows the minimum-torque lift
(J = 2.8) spent its last 15 iterations changing J by less than 2e-5 in all.
With ``rtol`` a run also counts as converged at an accepted iterate whose
objective changed by at most ``rtol`` of itself (:data:`REL_COUNT` times in a
row) and that holds every row of the problem, screened out or not, to
:data:`REL_VIOLATION` (the rows' own screening tolerance). The dense re-check
decides success as before.

SLSQP is SciPy's, driven by :func:`excavator_pin.sqp.slsqp` (the same
iterates; a run can start from another run's BFGS matrix, see
``hessian``).

:func:`blas_threads` limits the BLAS thread pools (threadpoolctl) while a
solver runs.
"""

from __future__ import annotations

import logging
import math
import time
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

from .errors import ExcavatorPinError
from .sqp import slsqp

if TYPE_CHECKING:  # pragma: no cover
    from .transcription import _Problem

__all__: list[str] = []

log = logging.getLogger(__name__)

#: a screened-out row that ends above 1 - margin by more than this is put back and the run repeated
SCREEN_TOL = 1e-6
#: a violation of the optimisation grid's limit smaller than this does not count as stalled (converging
#: iterates hover about the limit by 1e-4 .. 1e-3; the stalled solves below a minimum time by about 1e-2)
STALL_TOL = 2e-3
#: at most this many repeats of one run after screening left out a row that became active
SCREEN_ROUNDS = 30
#: from the third run of a screened solve on, each repeat also puts back the rows within this much more
#: below the screen than the last (the first two repeats add the broken rows and those above the screen)
SCREEN_WIDEN = 0.25
#: rows between the samples (:mod:`excavator_pin.offgrid`) off the constraint's sharp features (``Between.sharp``)
#: start out of a run whatever their value, and enter it, like any screened-out row, when one breaks its limit
BETWEEN_SHARP_ONLY = True
#: the run on every row after a failed screened solve leaves them out too (its end must still hold them)
FALLBACK_SHARP_ONLY = True
#: with ``rtol`` > 0 (:func:`run_slsqp`): a run counts as converged once the objective changed by at most
#: rtol of itself over this many consecutive iterations at an iterate that holds every row to this much
REL_COUNT = 1
REL_VIOLATION = 1e-6
#: the relative stop of the planner's minimum-torque solves (13 scripts x 4 phases at the scripts' durations:
#: 14 % fewer SLSQP iterations with either hydraulics, circuit 1,877 -> 1,607 and Table 1 1,507 -> 1,293;
#: objectives +5e-6 (circuit) and +5e-5 (Table 1) of themselves on average, at most +4e-4; 1e-5 stopped
#: the default Table-1 dump 0.1 % above its minimum, after one small step)
MIN_TORQUE_RTOL = 3e-6
#: the relative stop of the direct minimum-time solves (objective tf + eps J / tf, SLSQP's ftol 1e-9 absolute:
#: 13 scripts x 4 phases, circuit hydraulics, 12 % fewer iterations, durations at most 5e-6 of themselves longer)
DIRECT_RTOL = 1e-7


def run_slsqp(
    prob: _Problem,
    z0: np.ndarray,
    split,
    fun,
    grad,
    jac,
    *,
    bounds,
    maxiter: int,
    ftol: float,
    phase: str,
    stall: int = 0,
    hessian: np.ndarray | None = None,
    rtol: float = 0.0,
    from_start: bool = False,
    row_tol: float | None = None,
):
    """SLSQP on the rows of ``prob`` that are near their limits, repeated while a row left out became active.

    Args:
        prob: the discretised problem.
        z0: start of the decision vector.
        split: ``split(z) -> (x, tf)``.
        fun, grad: objective value and gradient of z from an evaluation dict (see :meth:`_Problem.evaluate`).
        jac: ``jac(e) -> (rows, len(z))`` constraint-ratio derivatives from an evaluation dict.
        bounds, maxiter, ftol: as for SciPy's SLSQP (maxiter is the budget of all repeats together).
        phase: for error messages.
        stall: stop (as failed) once the largest ratio above ``1 - margin`` has not fallen below
            99 % of its best value for this many iterations while above :data:`STALL_TOL` (0 =
            never); for solves that only need to find out whether a duration is feasible.
        hessian: SLSQP's BFGS matrix to start each run from (a previous result's ``hessian``,
            :func:`excavator_pin.sqp.slsqp`); None = the identity. The run on every row after a
            failed screened solve starts from the identity.
        rtol: the relative stop (0 = SLSQP's own test only; see the module docstring).
        from_start: with ``rtol``, the step from a run's start counts as the first change of the objective
            (a run from a start at its optimum can end after one iteration); False: the first accepted
            iterate only sets the reference (at least two iterations).
        row_tol: how far above ``1 - margin`` a row may end: at the relative stop, for a screened-out row
            (above it, the row is put back and the run repeated) and for the run to count as a success;
            None = :data:`REL_VIOLATION` and :data:`SCREEN_TOL` (1e-6 both).

    Returns:
        SciPy's result of the last run, with ``nit`` summed over the repeats,
        ``rows`` = (rows passed to SLSQP in the last run, all rows),
        ``rounds`` = number of runs, ``wall`` (s) and ``hessian`` (SLSQP's BFGS matrix at
        the end of the last run; None where SciPy's own driver ran).
    """
    opts = prob.opts
    limit = 1.0 - opts.margin
    t0 = time.perf_counter()
    screen_tol = SCREEN_TOL if row_tol is None else float(row_tol)
    stop_tol = REL_VIOLATION if row_tol is None else float(row_tol)

    # SLSQP asks for values at each line-search trial point and for derivatives at the accepted one. Most
    # trials of a converging run are accepted, so they are evaluated with their derivatives (counted on the
    # default cycle: 153 client evaluations per minimum-torque cycle against 238 value-only first); the
    # failing solves of the min-time search (stall > 0) backtrack often, so their trials are value-only and
    # the derivatives follow only where SLSQP asks (about 5 % less work than derivatives everywhere).
    trial_derivatives = stall <= 0

    def value(z):
        x, tf = split(z)
        return prob.evaluate(x, tf, trial_derivatives)

    def deriv(z):
        x, tf = split(z)
        return prob.evaluate(x, tf, True)

    def cons(z):
        e = value(z)
        r = e["ratio"] if prob.rows is None else e["ratio"][prob.rows]
        return limit - r

    def cons_jac(z):
        return -jac(deriv(z))

    worst: list[float] = []  # largest violation of the limit at each accepted iterate (stall test)
    state = {"stalled": False, "last": None, "restart": None, "converged": False, "small": 0, "f": None, "final": False}

    def halt(intermediate_result):
        x = np.copy(intermediate_result.x)
        r = prob.evaluate(*split(x), False)["ratio"]
        # stop a run as soon as an accepted iterate breaks a row it does not see: going on would optimise
        # a different problem; the next run, with that row, starts from the last iterate that held it
        if prob.rows is not None and not state["final"] and np.any(~keep & ~(r <= limit + screen_tol)):
            state["restart"] = state["last"]
            raise StopIteration
        state["last"] = x
        if rtol > 0:
            f, f0 = float(intermediate_result.fun), state["f"]
            state["f"] = f
            small = f0 is not None and abs(f - f0) <= rtol * abs(f)
            state["small"] = state["small"] + 1 if small else 0
            if state["small"] >= REL_COUNT and np.all(r <= limit + stop_tol):
                state["converged"] = True
                raise StopIteration
        if stall > 0:
            worst.append(float(np.max(r, initial=-math.inf)) - limit if np.all(np.isfinite(r)) else math.inf)
            if len(worst) > stall and worst[-1] > STALL_TOL and not min(worst[-stall:]) < 0.99 * min(worst[:-stall]):
                state["stalled"] = True
                raise StopIteration

    def run(z, budget, start=None):
        prob.select(None if keep.all() else np.flatnonzero(keep))
        state["last"], state["restart"] = np.asarray(z, float), None
        state["converged"], state["small"], state["f"] = False, 0, None
        if rtol > 0 and from_start:  # the first step counts as a change (SLSQP's own first call: cached)
            state["f"] = float(fun(value(z)))
        res = slsqp(
            lambda z: fun(value(z)),
            lambda z: grad(deriv(z)),
            cons,
            cons_jac,
            z,
            bounds,
            maxiter=budget,
            ftol=ftol,
            callback=halt,
            hessian=start,
        )
        if state["converged"]:
            res.success, res.status = True, 0
            res.message = f"Optimization terminated: objective changed by less than {rtol:g} of itself"
        log.debug("%s: SLSQP on %d of %d rows: %d it, %s", phase, keep.sum(), keep.size, res.nit, res.message[:60])
        return res

    def worst_of(res) -> float:
        r = prob.evaluate(*split(res.x), False)["ratio"]
        return float(np.max(r, initial=-math.inf)) if np.all(np.isfinite(r)) else math.inf

    try:
        e0 = prob.evaluate(*split(z0), False)
        ratio = e0["ratio"]
        screen = getattr(opts, "screen", -math.inf)
        smooth = e0.get("smooth") if BETWEEN_SHARP_ONLY else None  # rows between samples off a sharp feature

        def near(e: dict, threshold: float) -> np.ndarray:
            out = e["ratio"] >= threshold
            if smooth is not None and e.get("smooth") is not None:
                out &= ~e["smooth"]
            return out

        keep = near(e0, screen) | e0["is_global"] | ~np.isfinite(ratio)
        if ratio.size:
            keep[int(np.argmax(np.where(np.isfinite(ratio), ratio, np.inf)))] = True
        screened = not keep.all()
        z, nit, rounds = np.asarray(z0, float), 0, 0
        while True:
            # every repeat starts from the given matrix: a run cut short by a row it did not see ended with
            # a matrix of a few iterations, a worse start (the default dig: 53 iterations in all against 44)
            res = run(z, maxiter - nit, hessian)
            nit += int(res.nit)
            rounds += 1
            if state["stalled"]:
                res.message = f"stopped: the largest constraint violation stalled for {stall} iterations"
                break
            e_end = prob.evaluate(*split(res.x), False)
            ratio = e_end["ratio"]
            missed = ~keep & ~(ratio <= limit + screen_tol)
            if not missed.any() or nit >= maxiter or rounds > SCREEN_ROUNDS:
                break
            # from the third run on the band widens: with many control points each iterate moves many rows,
            # and restarts after 1-3 iterations each ate the budget (24 control points, Table 1: 13 repeats,
            # 100 iterations, then 100 more on every row)
            widen = SCREEN_WIDEN * max(0, rounds - 2)
            keep |= missed | near(e_end, screen - widen)
            z = state["restart"] if state["restart"] is not None else res.x
        ok = res.success and worst_of(res) <= limit + screen_tol
        if screened and not ok and stall == 0:
            # screening must not cost a solve: one more run on every row from the start, kept if better (but
            # the rows between samples off a sharp feature, which the end point must hold all the same)
            keep[:] = True
            if smooth is not None and FALLBACK_SHARP_ONLY:
                keep &= ~smooth
                state["final"] = True  # one run: it does not stop for a row it leaves out
            full = run(np.asarray(z0, float), maxiter)
            nit += int(full.nit)
            rounds += 1
            full_ok = full.success and worst_of(full) <= limit + screen_tol
            if full_ok or (not res.success and worst_of(full) < worst_of(res)):
                res = full
    except ExcavatorPinError as exc:
        raise ExcavatorPinError(f"{phase}: evaluation failed during the optimisation: {exc}") from exc
    finally:
        prob.select(None)
    res.nit = nit
    res.rows = (int(np.sum(keep)), int(keep.size))
    res.rounds = rounds
    res.wall = time.perf_counter() - t0
    return res


_CONTROLLER = None


@contextmanager
def blas_threads(n: int):
    """Limit the BLAS libraries (numpy's and SciPy's OpenBLAS) to ``n`` threads inside the block; 0 = untouched.

    The previous limits are restored on leaving, so a user's process setting
    is changed only while the planner runs.
    """
    global _CONTROLLER
    if n <= 0:
        yield
        return
    if _CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()
    with _CONTROLLER.limit(limits=int(n), user_api="blas"):
        yield
