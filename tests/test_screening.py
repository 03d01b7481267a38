"""Screened SLSQP runs: the relative stop (a run converged once the objective no longer moves relative to itself)."""

from __future__ import annotations

import numpy as np
import pytest

import excavator_pin as ep
from excavator_pin import screening
from excavator_pin.constraints import ExcavatorPhaseClient
from excavator_pin.planner import PlannerOptions
from excavator_pin.screening import run_slsqp
from excavator_pin.spline import BoundaryConditions
from excavator_pin.transcription import _initial_x, _Problem
from excavator_pin.truck import Truck


@pytest.fixture(scope="module")
def lift_setup(model):
    q0 = ep.inverse_bucket_pose(model, [4.9, 1.1, 2.95, 0.0])
    q1 = ep.inverse_bucket_pose(model, [5.8, 3.8, -2.7, 1.5708])
    client = ExcavatorPhaseClient(model, "lift", payload=2000.0, truck=Truck(), hydraulics="table1")
    return client, BoundaryConditions(q0, q1)


def _run(prob, x0, tf, rtol, ftol=1e-10, from_start=False, row_tol=None):
    return run_slsqp(
        prob,
        x0,
        lambda z: (z, tf),
        lambda e: e["J"],
        lambda e: e["dJ"],
        lambda e: e["dratio"],
        bounds=prob.bounds(),
        maxiter=100,
        ftol=ftol,
        phase="lift",
        rtol=rtol,
        from_start=from_start,
        row_tol=row_tol,
    )


@pytest.mark.parametrize("count", [1, 2])
def test_the_relative_stop_ends_a_run_early_at_a_point_that_holds_every_row(lift_setup, monkeypatch, count):
    monkeypatch.setattr(screening, "REL_COUNT", count)
    client, bc = lift_setup
    opts = PlannerOptions()
    tf = 5.5
    prob = _Problem(client, bc, opts, opts.samples)
    x0 = _initial_x(prob, tf, None)
    plain = _run(prob, x0, tf, 0.0)
    rel = _run(prob, x0, tf, 1e-4)
    assert plain.success and rel.success
    assert "objective changed by less than 0.0001 of itself" in rel.message
    assert rel.nit < plain.nit
    # every row (screened out or not) holds at the stop, and the objective is the converged one's to ~rtol
    e = prob.evaluate(rel.x, tf, False)
    assert np.max(e["ratio"]) <= 1.0 - opts.margin + screening.REL_VIOLATION
    J, J_ref = e["J"], prob.evaluate(plain.x, tf, False)["J"]
    assert abs(J - J_ref) <= 1e-3 * J_ref


def test_without_rtol_the_run_is_slsqps(lift_setup):
    # rtol = 0 is SLSQP's own absolute test: the same iterates as before the option existed
    client, bc = lift_setup
    opts = PlannerOptions()
    prob = _Problem(client, bc, opts, opts.samples)
    x0 = _initial_x(prob, 5.5, None)
    a, b = _run(prob, x0, 5.5, 0.0, 1e-7), _run(prob, x0, 5.5, 0.0, 1e-7)
    assert a.message == "Optimization terminated successfully"
    assert np.array_equal(a.x, b.x) and a.nit == b.nit


def test_from_start_a_run_at_its_optimum_ends_after_one_iteration(lift_setup):
    """from_start: the step from the run's start counts as a change of the objective, so a run started next to its
    (converged) optimum ends after one iteration, at a point that holds every row with the same objective to
    rtol; without it at least two; from a cold start it changes nothing when the first step moves J a lot."""
    client, bc = lift_setup
    opts = PlannerOptions()
    tf = 5.5
    prob = _Problem(client, bc, opts, opts.samples)
    x0 = _initial_x(prob, tf, None)
    opt = _run(prob, x0, tf, 0.0)
    assert opt.success
    near = opt.x + 1e-4 * np.random.default_rng(5).standard_normal(opt.x.size)  # m / rad: just off the optimum
    again = _run(prob, near, tf, 1e-4, from_start=True)
    twice = _run(prob, near, tf, 1e-4)
    assert again.success and again.nit == 1 and twice.success and twice.nit >= 2
    e = prob.evaluate(again.x, tf, False)
    assert np.max(e["ratio"]) <= 1.0 - opts.margin + screening.REL_VIOLATION
    assert abs(e["J"] - prob.evaluate(opt.x, tf, False)["J"]) <= 1e-4 * e["J"]
    cold, cold_from = _run(prob, x0, tf, 1e-4), _run(prob, x0, tf, 1e-4, from_start=True)
    assert cold_from.nit >= cold.nit - 1 and cold_from.nit > 3


def test_row_tol_lets_the_stop_accept_rows_that_close_to_the_limit_and_no_closer(lift_setup):
    """row_tol: the relative stop accepts an iterate whose rows are within row_tol above 1 - margin (not
    1e-6), so a run ends no later, at a point that holds every row to row_tol, with the objective of the
    tighter run's to about rtol; screened-out rows are held to it as well."""
    client, bc = lift_setup
    opts = PlannerOptions()
    tf = 5.5
    prob = _Problem(client, bc, opts, opts.samples)
    x0 = _initial_x(prob, tf, None)
    tight, loose = _run(prob, x0, tf, 1e-4), _run(prob, x0, tf, 1e-4, row_tol=1e-3)
    assert tight.success and loose.success and loose.nit <= tight.nit
    limit = 1.0 - opts.margin
    for res, tol in ((tight, screening.REL_VIOLATION), (loose, 1e-3)):
        assert np.max(prob.evaluate(res.x, tf, False)["ratio"]) <= limit + tol
    J, J_tight = prob.evaluate(loose.x, tf, False)["J"], prob.evaluate(tight.x, tf, False)["J"]
    assert abs(J - J_tight) <= 2e-3 * J_tight
