"""Optimiser: gradients against FD, better than quintic, min-time convergence, honest failures."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import excavator_pin as ep
from excavator_pin.constraints import ExcavatorPhaseClient, Limits
from excavator_pin.planner import PlannerOptions, solve_min_time, solve_min_time_direct, solve_min_torque
from excavator_pin.soil import PRESETS, SoilModel, Terrain
from excavator_pin.spline import BoundaryConditions
from excavator_pin.transcription import _Problem, _weights
from excavator_pin.truck import Truck


def _initial_x_of(prob):
    from excavator_pin.transcription import _initial_x

    return _initial_x(prob, 4.0, None)


def pose(model, x, z, a, s=0.0):
    return ep.inverse_bucket_pose(model, [x, z, a, s])


@pytest.fixture(scope="module")
def dig_setup(model):
    q0, q1 = pose(model, 7.6, 0.3, -1.75), pose(model, 4.9, 1.1, 2.95)
    guess = np.array([q0, pose(model, 7.2, -0.6, -1.95), pose(model, 5.4, -0.6, -2.6), q1])
    sm = SoilModel.for_bucket(PRESETS["loam"], Terrain.flat(), model.bucket)
    return ExcavatorPhaseClient(model, "dig", soil=sm), BoundaryConditions(q0, q1), guess


@pytest.fixture(scope="module")
def return_setup(model):
    q0, q1 = pose(model, 5.8, 3.8, -1.3, 1.5708), pose(model, 7.6, 0.3, -1.75)
    client = ExcavatorPhaseClient(model, "return", limits=Limits(clearance=0.05), hydraulics="table1")
    return client, BoundaryConditions(q0, q1)


def _check_gradients(prob, x, tf):
    e = prob.evaluate(x, tf)
    h = 1e-6
    fdJ = np.empty_like(x)
    fdR = np.empty((len(e["ratio"]), len(x)))
    for j in range(len(x)):
        d = np.zeros_like(x)
        d[j] = h
        ep_, em = prob.evaluate(x + d, tf, False), prob.evaluate(x - d, tf, False)
        fdJ[j] = (ep_["J"] - em["J"]) / (2 * h)
        fdR[:, j] = (ep_["ratio"] - em["ratio"]) / (2 * h)
    assert np.max(np.abs(e["dJ"] - fdJ)) / np.max(np.abs(fdJ)) < 1e-5
    # constraint rows: relative to the largest entry of each row (skip rows that are ~0), plus the central
    # difference's own round-off, eps / h = 2.2e-10 for O(1) ratios (it dominates rows whose derivatives are
    # ~1e-6: the filling dig's near-idle pressure rows, whose FD error grows as h shrinks)
    scale = np.max(np.abs(fdR), axis=1)
    keep = scale > 1e-6
    err = np.max(np.abs(e["dratio"] - fdR), axis=1)[keep]
    assert np.all(err < 1e-5 * scale[keep] + np.finfo(float).eps / h), np.max(err / scale[keep])
    # and the tf derivatives used by the direct formulation
    ep_, em = prob.evaluate(x, tf + h, False), prob.evaluate(x, tf - h, False)
    assert e["dJ_dtf"] == pytest.approx((ep_["J"] - em["J"]) / (2 * h), rel=1e-5)
    fd_tf = (ep_["ratio"] - em["ratio"]) / (2 * h)
    assert np.max(np.abs(e["dratio_dtf"] - fd_tf)) <= 1e-5 * max(1.0, np.max(np.abs(fd_tf)))


def test_gradients_dig_against_finite_differences(dig_setup):
    client, bc, guess = dig_setup
    prob = _Problem(client, bc, PlannerOptions(), 15)
    from excavator_pin.transcription import _initial_x

    x = _initial_x(prob, 4.0, guess)
    _check_gradients(prob, x, 4.0)


@pytest.mark.parametrize("phase", ["lift", "dump", "return"])
def test_gradients_other_phases(model, rng, phase):
    q0, q1 = pose(model, 4.9, 1.1, 2.95), pose(model, 5.8, 3.8, -2.7, 1.5708)
    if phase == "dump":
        q0, q1 = q1, pose(model, 5.8, 3.8, -1.3, 1.5708)
    # with a truck, so that the truck constraint's gradients (through its smooth band) are checked too
    client = ExcavatorPhaseClient(model, phase, payload=2000.0, dump_angles=(-2.7, -1.3), truck=Truck())
    prob = _Problem(client, BoundaryConditions(q0, q1), PlannerOptions(), 11)
    e = prob.evaluate(_initial_x_of(prob), 4.0, False)
    assert any(c.name == "truck" for c in e["ev"].constraints)
    from excavator_pin.transcription import _initial_x

    x = _initial_x(prob, 4.0, None) + 0.01 * rng.standard_normal(prob.nx)
    lo, hi = np.tile(client.q_lower, prob.nfree), np.tile(client.q_upper, prob.nfree)
    _check_gradients(prob, np.clip(x, lo + 1e-3, hi - 1e-3), 4.0)


def _objective_of(client, q, v, a, tf):
    ev = client.evaluate(q, v, a, False)
    r = ev.tau / client.tau_max
    return tf * float(np.sum(_weights(len(q)) * np.sum(r * r, axis=1)))


def test_min_torque_beats_quintic(return_setup):
    client, bc = return_setup
    tf = 4.5
    res = solve_min_torque(client, bc, tf, phase="return")
    assert res.success, res.message
    s = res.t / tf
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    dblend = (30 * s**2 - 60 * s**3 + 30 * s**4) / tf
    ddblend = (60 * s - 180 * s**2 + 120 * s**3) / tf**2
    dq = bc.q1 - bc.q0
    J_quintic = _objective_of(client, bc.q0 + np.outer(blend, dq), np.outer(dblend, dq), np.outer(ddblend, dq), tf)
    assert res.objective < J_quintic
    assert res.avg_sq_torque == pytest.approx(res.objective / tf)


def test_min_time_really_converged(return_setup):
    client, bc = return_setup
    res = solve_min_time(client, bc, 4.5, phase="return")
    assert res.success, res.message
    assert res.active_constraints  # some limit stops it from going faster
    shorter = solve_min_torque(client, bc, 0.97 * res.tf, phase="return")
    assert not shorter.success
    # the direct formulation lands close (within 5 %)
    direct = solve_min_time_direct(client, bc, 1.2 * res.tf, phase="return")
    assert direct.tf == pytest.approx(res.tf, rel=0.05)


def test_direct_relative_stop_ends_earlier_near_the_same_minimum(return_setup):
    """``solve_min_time_direct(rtol=)``: a looser relative stop (the library polish's) takes no more SLSQP
    iterations and lands within 1e-3 of the default's duration, both passing the dense re-check; a started
    solve from the converged trajectory then stops almost at once. A bad rtol is refused."""
    client, bc = return_setup
    ref = solve_min_time_direct(client, bc, 4.5, phase="return")
    loose = solve_min_time_direct(client, bc, 4.5, phase="return", rtol=1e-4)
    assert ref.success and loose.success, (ref.message, loose.message)
    assert loose.iterations <= ref.iterations and loose.tf == pytest.approx(ref.tf, rel=1e-3)
    again = solve_min_time_direct(client, bc, ref.tf, phase="return", x0=ref._x, rtol=1e-4)
    assert again.success and again.iterations <= 5 and again.tf == pytest.approx(ref.tf, rel=1e-3)
    with pytest.raises(ep.ExcavatorPinError, match="rtol"):
        solve_min_time_direct(client, bc, 4.5, phase="return", rtol=1.5)


def test_min_torque_polish_stop_from_the_optimum_is_short_and_verified(return_setup):
    """solve_min_torque with the polish's stop (rtol 1e-4 from the start, rows to 1e-4) from its own converged
    trajectory: at most two iterations, the dense re-check passes, J the same to 1e-4; bad values refused."""
    client, bc = return_setup
    ref = solve_min_torque(client, bc, 5.0, phase="return")
    again = solve_min_torque(client, bc, 5.0, phase="return", x0=ref._x, rtol=1e-4, rtol_from_start=True, row_tol=1e-4)
    assert ref.success and again.success, again.message
    assert again.iterations <= 2 and again.objective == pytest.approx(ref.objective, rel=1e-4)
    for bad in ({"rtol": -1.0}, {"row_tol": 0.1}):
        with pytest.raises(ep.ExcavatorPinError, match=next(iter(bad))):
            solve_min_torque(client, bc, 5.0, phase="return", **bad)


def test_direct_polish_stop_from_the_optimum_is_short_and_verified(return_setup):
    """The polish's stop (rtol 1e-4 counted from the start, rows to 1e-4 of 1 - margin) from a converged
    trajectory: one or two iterations, the dense re-check passes, the same duration to 2e-4; a row_tol
    beyond OPT_TOL (the package's own "holds the grid's limit") is refused."""
    from excavator_pin.recheck import OPT_TOL, RATIO_TOL

    client, bc = return_setup
    ref = solve_min_time_direct(client, bc, 4.5, phase="return")
    kw = {"phase": "return", "x0": ref._x, "rtol": 1e-4, "rtol_from_start": True, "row_tol": 1e-4}
    again = solve_min_time_direct(client, bc, ref.tf, **kw)
    assert ref.success and again.success, again.message
    assert again.iterations <= 2 and again.tf == pytest.approx(ref.tf, rel=2e-4)
    assert max(again.constraint_ratios.values()) <= 1.0 + RATIO_TOL
    with pytest.raises(ep.ExcavatorPinError, match="row_tol"):
        solve_min_time_direct(client, bc, 4.5, phase="return", row_tol=2 * OPT_TOL)


def test_impossible_requests_fail_honestly(model, dig_setup, return_setup):
    client, bc = return_setup
    r = solve_min_torque(client, bc, 0.3, phase="return")
    assert not r.success and "violated" in r.message and "ratio" in r.message
    dclient, dbc, guess = dig_setup
    sm = dclient.soil
    greedy = ExcavatorPhaseClient(model, "dig", soil=sm, limits=Limits(min_volume=60.0))
    r = solve_min_torque(greedy, dbc, 4.0, guess=guess, phase="dig")
    assert not r.success and "soil_volume" in r.message
    with pytest.raises(ep.PoseError):
        pose(model, 14.0, 0.0, -1.0)


@pytest.mark.parametrize("control_points", [8, 10])
def test_arm_client_is_planned_by_the_same_core(control_points):
    import example_robot_data as erd

    from excavator_pin.arm import OpenChainClient

    client = OpenChainClient(erd.load("ur5").model)
    bc = BoundaryConditions(np.zeros(6), np.array([1.5, -1.0, 1.2, 0.5, -0.5, 1.0]))
    opts = PlannerOptions(control_points=control_points)
    slow = solve_min_torque(client, bc, 2.0, options=opts)
    assert slow.success, slow.message
    fast = solve_min_time(client, bc, 2.0, options=opts)
    assert fast.success and fast.tf < 2.0 and "velocity" in fast.active_constraints
    assert not solve_min_torque(client, bc, 0.97 * fast.tf, options=opts).success
    # the paper's search and the direct formulation agree (24 free variables at 10 control points)
    direct = solve_min_time_direct(client, bc, 2.0, options=opts)
    assert direct.success and abs(direct.tf - fast.tf) < 0.03 * fast.tf


def test_grid_refinement_resolves_between_sample_violations(return_setup):
    """With many control points a limit can be exceeded between the 31 samples; refining the grid fixes it.

    Here the flow, with the flow rows on the samples (``rate_hull = 0``); on the hull (the default) they
    hold everywhere, and the same solve passes without a refinement."""
    client, bc = return_setup
    sampled = {"control_points": 12, "rate_hull": 0, "add_samples": 0}
    coarse = solve_min_torque(client, bc, 4.5, options=PlannerOptions(refine=0, **sampled), phase="return")
    assert not coarse.success and "violated on the 151-sample re-check grid" in coarse.message
    assert "flow" in coarse.message
    fine = solve_min_torque(client, bc, 4.5, options=PlannerOptions(**sampled), phase="return")
    assert fine.success, fine.message
    assert "refined to 61 samples" in fine.message
    assert len(fine.t) == 5 * 60 + 1  # the re-check grid grows with the optimisation grid
    assert max(fine.constraint_ratios.values()) <= 1.0 + 1e-3
    hull = solve_min_torque(client, bc, 4.5, options=PlannerOptions(control_points=12, refine=0), phase="return")
    assert hull.success and "refined" not in hull.message, hull.message
    assert max(hull.constraint_ratios.values()) <= 1.0 + 1e-3


def test_samples_added_where_the_recheck_failed_resolve_it_on_the_same_grid(return_setup):
    """Instead of doubling the grid, samples at the peaks where the re-check grid exceeded a limit; the
    re-check grid stays 5 x the uniform grid and every constraint holds on it."""
    client, bc = return_setup
    opts = PlannerOptions(control_points=12, rate_hull=0, refine=0)
    coarse = solve_min_torque(client, bc, 4.5, options=replace(opts, add_samples=0), phase="return")
    assert not coarse.success and "violated on the 151-sample re-check grid" in coarse.message
    r = solve_min_torque(client, bc, 4.5, options=opts, phase="return")
    assert r.success, r.message
    assert "samples added where the re-check grid exceeded a limit" in r.message and "refined" not in r.message
    assert 0 < len(r.added_samples) <= 3 * opts.add_samples * 4 and len(r.t) == 151
    assert max(r.constraint_ratios.values()) <= 1.0 + 1e-3
    # the violation was between the samples: the added ones lie near it (normalised time)
    t_bad = float(coarse.message.split("at t = ")[1].split(" s")[0]) / 4.5
    assert np.min(np.abs(r.added_samples - t_bad)) < 1.0 / 30
    # a solve given those samples from the start needs no repeat
    again = solve_min_torque(client, bc, 4.5, options=opts, x0=r._x, phase="return", extra_samples=r.added_samples)
    assert again.success and again.objective == pytest.approx(r.objective, rel=1e-3)


def test_a_repeated_solve_starts_from_the_converged_bfgs_matrix(return_setup, monkeypatch):
    """Samples added after a failed re-check: the repeat starts SLSQP from the matrix the converged solve
    ended with (planner.WARM_RESOLVE), and reaches the cold repeat's answer, checked on the dense grid."""
    import excavator_pin.planner as planner

    client, bc = return_setup
    opts = PlannerOptions(control_points=12, rate_hull=0, refine=0)
    starts = []
    original = planner.run_slsqp

    def spy(*a, **kw):
        starts.append(kw.get("hessian"))
        return original(*a, **kw)

    monkeypatch.setattr(planner, "run_slsqp", spy)
    warm = solve_min_torque(client, bc, 4.5, options=opts, phase="return")
    assert warm.success and len(warm.added_samples) > 0, warm.message
    assert starts[0] is None and all(h is not None for h in starts[1:]) and len(starts) >= 2
    monkeypatch.setattr(planner, "WARM_RESOLVE", False)
    starts.clear()
    cold = solve_min_torque(client, bc, 4.5, options=opts, phase="return")
    assert cold.success and all(h is None for h in starts)
    assert warm.objective == pytest.approx(cold.objective, rel=1e-3)
    assert max(warm.constraint_ratios.values()) <= 1.0 + 1e-3


def test_a_solve_given_a_bfgs_matrix_reaches_the_same_optimum_in_fewer_iterations(return_setup):
    """hessian=: a solve of the same problem from a perturbed start, given the BFGS matrix a converged solve
    ended with, reaches the identity start's optimum (solver tolerance) in fewer iterations; hessian=None
    is the default solve bit for bit, and a matrix of the wrong size is ignored (the identity's path)."""
    client, bc = return_setup
    opts = PlannerOptions(control_points=9, rate_hull=0)
    ref = solve_min_torque(client, bc, 4.5, options=opts, phase="return")
    assert ref.success and ref._hessian is not None
    n = ref._x.size
    assert len(ref._hessian) == n * (n + 1) // 2
    x0 = ref._x + 0.02 * np.random.default_rng(3).standard_normal(n)
    cold = solve_min_torque(client, bc, 4.5, options=opts, x0=x0, phase="return")
    warm = solve_min_torque(client, bc, 4.5, options=opts, x0=x0, phase="return", hessian=ref._hessian)
    assert cold.success and warm.success, (cold.message, warm.message)
    assert warm.iterations < cold.iterations
    assert warm.objective == pytest.approx(cold.objective, rel=1e-5)
    assert np.max(np.abs(warm.control_points - cold.control_points)) < 1e-2
    assert max(warm.constraint_ratios.values()) <= 1.0 + 1e-3  # the dense re-check, as for any solve
    none = solve_min_torque(client, bc, 4.5, options=opts, x0=x0, phase="return", hessian=None)
    wrong = solve_min_torque(client, bc, 4.5, options=opts, x0=x0, phase="return", hessian=np.ones(3))
    for r in (none, wrong):
        assert np.array_equal(r.control_points, cold.control_points) and r.objective == cold.objective
        assert r.iterations == cold.iterations


def test_min_time_search_judges_feasibility_not_convergence(return_setup):
    """Warm starts with a tiny budget rarely converge, but a feasible iterate still proves a duration."""
    client, bc = return_setup
    # the paper's search alone (no direct bracket), so that the bracketing steps are judged by solves
    r = solve_min_time(client, bc, 5.0, options=PlannerOptions(search_maxiter=5), phase="return", direct=False)
    assert r.success, r.message
    assert "not bracketed" in r.message
    assert sum(ok for _, ok in r.evaluations) >= 2
    assert not solve_min_torque(client, bc, 0.97 * r.tf, phase="return").success
    with pytest.raises(ep.ExcavatorPinError, match="refine"):
        PlannerOptions(refine=-1)


def _stub_search(monkeypatch, feasible_from: float, converged_from: float, active=("stub",), direct=None):
    """Stand-ins for the solvers used by the search: feasible (holding the margin) iterates for
    tf >= feasible_from, SLSQP convergence for tf >= converged_from; every solve refines its grid once."""
    import types

    import excavator_pin.search as se

    calls = []

    def fake(client, bc, tf, *, options, guess=None, x0=None, phase="", stall=0, extra_samples=None):
        calls.append((tf, options.samples, None if x0 is None else float(x0[0])))
        M = 2 * options.samples - 1 if options.refine > 0 else options.samples
        feasible, converged = tf >= feasible_from, tf >= converged_from
        return types.SimpleNamespace(
            tf=tf, iterations=1, _samples=M, _feasible=feasible, _holds_margin=feasible, _converged=converged,
            success=feasible and converged, _x=np.full(3, tf), constraint_ratios={"stub": 0.9 if feasible else 1.5},
            active_constraints=list(active), message=f"stub at {tf:.3f} s", mode="min-torque",
        )  # fmt: skip

    def fake_as_is(self, tf, x):
        return types.SimpleNamespace(_holds_margin=False, _feasible=False)

    monkeypatch.setattr(se, "solve_min_torque", fake)
    monkeypatch.setattr(se, "_precheck", lambda *args: None)
    monkeypatch.setattr(se._Search, "as_is", fake_as_is)
    monkeypatch.setattr(se, "solve_min_time_direct", lambda *a, **k: direct)
    bc = BoundaryConditions(np.zeros(3), np.ones(3))
    return se, bc, calls


def test_min_time_fallback_is_not_called_minimal(monkeypatch):
    """If the polish at the shortest feasible tf fails, the converged longer one is returned, labelled honestly.

    Feasible iterates for tf >= 3 s, SLSQP convergence only for tf >= 4 s, and every solve refines its grid
    once (the search must not compound the doublings). No direct result: the paper's bracketing.
    """
    se, bc, calls = _stub_search(monkeypatch, 3.0, 4.0)
    r = se.solve_min_time(object(), bc, 5.0, options=PlannerOptions(), direct=False)
    assert r.success and r.tf >= 4.0
    assert "not proven minimal" in r.message and "minimum time" not in r.message
    assert r.flags == ("not proven minimal",)  # structured, set where the search decides it
    assert max(M for _, M, _ in calls) <= (31 - 1) * 2**2 + 1  # at most `refine` doublings over the whole search


def test_min_time_without_an_active_limit_is_not_a_minimum(monkeypatch):
    """A search that ends where no limit binds cannot have found a minimum time (e.g. refine = 0)."""
    se, bc, _ = _stub_search(monkeypatch, 3.0, 3.0, active=())
    r = se.solve_min_time(object(), bc, 5.0, options=PlannerOptions(), direct=False)
    assert not r.success and "not a minimum time" in r.message
    assert r.flags == ("not a minimum time",)


def test_min_time_search_does_not_take_a_local_failure_for_infeasibility(monkeypatch):
    """A solve from the shortest feasible duration's trajectory fails below 3 s (a local failure, as the
    old search had with the truck behind the machine), but one from the direct formulation's trajectory
    succeeds down to 2.5 s: the search must try it before calling a duration infeasible."""
    import types

    direct = types.SimpleNamespace(
        tf=3.2, iterations=5, _samples=31, _feasible=True, _holds_margin=True, _converged=True, success=True,
        _x=np.full(3, -1.0), constraint_ratios={"stub": 0.99}, active_constraints=["stub"], message="direct",
        mode="min-time-direct",
    )  # fmt: skip
    # the bracket's second direct solve (from the cold start) fails here, so the cold start is a start of its own
    failed = types.SimpleNamespace(**{**vars(direct), "_holds_margin": False, "_feasible": False, "success": False})
    se, bc, calls = _stub_search(monkeypatch, 2.5, 2.5, direct=failed)
    fake = se.solve_min_torque

    def picky(client, bc, tf, *, options, guess=None, x0=None, phase="", stall=0, extra_samples=None):
        r = fake(client, bc, tf, options=options, guess=guess, x0=x0, phase=phase, stall=stall)
        if tf < 3.0 and (x0 is None or x0[0] != -1.0):  # only the direct formulation's start works below 3 s
            r._feasible = r._holds_margin = r._converged = r.success = False
        return r

    monkeypatch.setattr(se, "solve_min_torque", picky)
    r = se.solve_min_time(object(), bc, 5.0, options=PlannerOptions(tf_tol=0.01), direct=direct)
    assert r.success, r.message
    assert r.tf < 2.5 * 1.011 and r.tf >= 2.5  # within the tolerance of the true minimum, below the direct's
    assert "local minimum" in r.message and "bracketed by the direct formulation's 3.200 s" in r.message
    # a duration was judged infeasible only after every start failed there
    bad = [tf for tf, ok in r.evaluations if not ok]
    assert bad and all(sum(1 for t, _, _ in calls if t == tf) == 3 for tf in bad)
    assert direct.message == "direct"  # the caller's result is left alone


def _stub_direct(tf, x0, **kw):
    import types

    fields = dict(
        tf=tf, iterations=5, _samples=31, _feasible=True, _holds_margin=True, _converged=True, success=True,
        _x=np.full(3, x0), constraint_ratios={"stub": 0.99}, active_constraints=["stub"], message=f"direct {tf}",
        mode="min-time-direct",
    )  # fmt: skip
    return types.SimpleNamespace(**{**fields, **kw})


def test_min_time_brackets_with_the_shorter_of_two_direct_minima(monkeypatch):
    """The direct formulation from the script's start stops at a local minimum (3.2 s); from the cold start,
    time-scaled to COLD_DIRECT x that, it finds 2.6 s. The search brackets with the shorter, says which start
    found it, and judges a duration infeasible only after the solves from both direct trajectories fail; the
    cold start is not solved again (the direct solve from it stands for it)."""
    true_min = 2.55
    first = _stub_direct(3.2, -1.0)
    seen = []

    def cold_direct(client, bc, tf, **kw):
        seen.append(tf)
        return _stub_direct(2.6, -2.0)

    se, bc, calls = _stub_search(monkeypatch, true_min, true_min)
    monkeypatch.setattr(se, "solve_min_time_direct", cold_direct)
    opts = PlannerOptions(tf_tol=0.01)
    r = se.solve_min_time(object(), bc, 5.0, options=opts, direct=first)
    assert seen == [pytest.approx(se.COLD_DIRECT * 3.2)]
    assert r.success and true_min <= r.tf <= 2.6, r.message
    assert "3.200 s (given) and 2.600 s (from the cold start at 2.880 s)" in r.message
    assert "local minimum" in r.message
    assert r.evaluations[:2] == [(3.2, True), (2.6, True)]
    bad = [tf for tf, ok in r.evaluations if not ok]
    assert bad and max(bad) >= r.tf * (1 - opts.tf_tol) * (1 - 1e-12)  # within the tolerance, and no closer
    for tf in bad:
        starts = {x for t, _, x in calls if t == tf}
        assert {-1.0, -2.0} <= starts and None not in starts  # both direct trajectories, not the cold start


def test_min_time_search_judges_one_duration_when_the_direct_result_is_the_minimum(monkeypatch):
    """Both direct solves reach the same minimum, which is the true one: the search judges tf (1 - tf_tol)
    once, from that trajectory (one start, not two copies of it), and stops."""
    se, bc, calls = _stub_search(monkeypatch, 3.2, 3.2, direct=_stub_direct(3.2 * (1 + 1e-9), -1.0))
    opts = PlannerOptions(tf_tol=0.01)
    r = se.solve_min_time(object(), bc, 5.0, options=opts, direct=_stub_direct(3.2, -1.0))
    assert r.success and r.tf == pytest.approx(3.2), r.message
    assert "the same minimum from the cold start" in r.message
    assert [ok for _, ok in r.evaluations] == [True, True, False]
    assert r.evaluations[2][0] == pytest.approx(3.2 * (1 - opts.tf_tol))
    below = [c for c in calls if c[0] < 3.2]
    assert [x for _, _, x in below] == [-1.0]


def test_min_time_steps_down_geometrically_and_closes_the_bracket_by_geometric_bisection(monkeypatch):
    """From a direct result 30 % above the true minimum: steps of (1 - tol)^n, n = 1, 2, 4, 8, 16 (capped at
    _MAX_STEP), then halving the exponent, so the final bracket is exactly (1 - tol) wide."""
    se, bc, _ = _stub_search(monkeypatch, 2.5, 2.5, direct=_stub_direct(3.25, -1.0))
    tol = 0.01
    r = se.solve_min_time(object(), bc, 5.0, options=PlannerOptions(tf_tol=tol), direct=_stub_direct(3.25, -1.0))
    assert r.success and 2.5 <= r.tf <= 2.5 / (1 - tol), r.message
    judged = [tf for tf, _ in r.evaluations[2:]]
    exps = np.log(np.array(judged) / 3.25) / np.log(1 - tol)
    # the descent: cumulative exponents 1, 3, 7, 15, 31 (the first infeasible), then bisection 23, 19|27, ...
    assert np.allclose(exps[:5], [1, 3, 7, 15, 31])
    assert np.allclose(exps, np.round(exps), atol=1e-6)  # every judged duration is 3.25 (1 - tol)^k
    assert len(judged) == 5 + 4  # 16 = 2^4: four bisections
    lo = max(tf for tf, ok in r.evaluations if not ok and tf < r.tf)
    assert lo == pytest.approx(r.tf * (1 - tol))


def test_min_time_refuses_end_poses_that_break_a_limit(return_setup):
    client, bc = return_setup
    high = ExcavatorPhaseClient(client.model, "return", limits=Limits(clearance=1.0))  # the end pose is at 0.3 m
    r = solve_min_time(high, bc, 4.5, phase="return")
    assert not r.success and "the end pose breaks 'clearance'" in r.message


def test_end_poses_inside_the_margin_or_overloaded_at_rest_are_refused(return_setup):
    client, bc = return_setup
    # the end pose's outline is about 0.30 m above the ground: inside the 1 % margin of a 0.296 m clearance
    tight = ExcavatorPhaseClient(client.model, "return", limits=Limits(clearance=0.296))
    r = solve_min_torque(tight, bc, 4.5, phase="return")
    assert not r.success and "within the optimisation margin of 'clearance'" in r.message
    # holding the boom at rest already needs more than a 8 MPa relief pressure
    weak = ExcavatorPhaseClient(
        client.model, "return", limits=Limits(clearance=0.05, relief_pressure=8e6), hydraulics="table1"
    )
    for solve in (solve_min_torque, solve_min_time, solve_min_time_direct):
        r = solve(weak, bc, 4.5, phase="return")
        assert not r.success and "pose breaks 'pressure'" in r.message and not r.active_constraints
    with pytest.raises(ep.ExcavatorPinError, match="tf must be a positive duration"):
        solve_min_time(weak, bc, -1.0)


def test_options_accept_numpy_numbers():
    o = PlannerOptions(control_points=np.int64(10), ftol=np.float32(1e-6))
    assert o.control_points == 10 and type(o.control_points) is int and type(o.ftol) is float


def test_end_pose_messages_name_the_pose_and_the_distance_in_metres(return_setup):
    """The precheck names the script pose to edit and how far (m) the clearance is missed."""
    import re

    import pinocchio as pin

    client, bc = return_setup
    model = client.model
    high = ExcavatorPhaseClient(model, "return", limits=Limits(clearance=1.0))
    labels = {"start_label": "[dump] end (= [return] start)", "end_label": "[return] end"}
    for solve in (solve_min_torque, solve_min_time, solve_min_time_direct):
        r = solve(high, bc, 4.5, phase="return", **labels)
        assert not r.success
        m = re.search(r"\[return\] end breaks 'clearance' by ([0-9.]+) m \(outline point (\d+); ratio", r.message)
        assert m, r.message
        assert "[dump] end" not in r.message  # the start pose (bucket at 3.8 m) is fine
    # the distance, by an independent route: Pinocchio's bucket frame and the outline in it
    q = ep.close_loops(model, bc.q1)
    data = model.pin_model.createData()
    pin.framesForwardKinematics(model.pin_model, data, q)
    M = data.oMf[model.bucket_frame]
    z = [float((M.act(np.array([x, 0.0, zz])))[2]) for x, zz in model.bucket.outline]
    assert float(m.group(1)) == pytest.approx(1.0 - min(z), abs=1e-3)
    assert int(m.group(2)) == int(np.argmin(z))
    # without labels the generic wording stays
    r = solve_min_torque(high, bc, 4.5, phase="return")
    assert "the end pose breaks 'clearance' by" in r.message


class _Cart:
    """A unit mass on a line (double integrator): force F = m a with |F| <= F_max and |v| <= v_max.

    Its rest-to-rest minimum time is known in closed form (bang-bang), an independent bound for the planner.
    """

    na = 1

    def __init__(self, mass=2.0, f_max=4.0, v_max=1.5, threads=None):
        self.mass, self.f_max, self.v_max = mass, f_max, v_max
        self.tau_max = np.array([f_max])
        self.q_lower, self.q_upper = np.array([-10.0]), np.array([10.0])
        self.threads = threads  # records the BLAS thread limits seen by evaluate

    def evaluate(self, q, v, a, derivatives):
        from excavator_pin.problem import Constraint, Evaluation

        if self.threads is not None:
            from threadpoolctl import threadpool_info

            self.threads.append(max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"))
        M = len(q)
        tau = self.mass * a
        one = np.ones((M, 1, 1))
        cons = [
            Constraint("force", np.hstack([tau, -tau]) / self.f_max, d_tau=np.concatenate([one, -one], 1) / self.f_max),
            Constraint("speed", np.hstack([v, -v]) / self.v_max, d_v=np.concatenate([one, -one], 1) / self.v_max),
        ]
        z = np.zeros((M, 1, 1))
        return Evaluation(tau, z, z, self.mass * one, None, cons)

    def bang_bang(self, distance, slack=1.0):
        """Minimum time (s) over any trajectory with the limits scaled by ``slack``."""
        amax, vmax = slack * self.f_max / self.mass, slack * self.v_max
        if distance >= vmax**2 / amax:
            return distance / vmax + vmax / amax
        return 2.0 * np.sqrt(distance / amax)


def test_line_search_is_bracketed_by_the_direct_result_and_above_the_bang_bang_bound():
    cart = _Cart()
    bc = BoundaryConditions(np.array([0.0]), np.array([4.0]))
    opts = PlannerOptions()
    direct = solve_min_time_direct(cart, bc, 6.0, options=opts)
    assert direct.success, direct.message
    r = solve_min_time(cart, bc, 6.0, options=opts, direct=direct)
    assert r.success and r.mode == "min-time", r.message
    assert r.evaluations[0] == (direct.tf, True)  # the bracket's upper end
    assert r.tf <= direct.tf * (1 + 1e-12) and "bracketed by the direct formulation's" in r.message
    # no trajectory beats bang-bang at the real limits (the dense re-check allows 1 + 1e-3), and a smooth
    # spline with the 1 % margin cannot come close to it
    assert cart.bang_bang(4.0, 1.0 + 1e-3) <= r.tf <= 1.6 * cart.bang_bang(4.0)
    assert max(r.constraint_ratios.values()) <= 1.0 + 1e-3 and r.active_constraints
    # the search judged the duration just below infeasible from every start, and solving there fails again
    below = [tf for tf, ok in r.evaluations if not ok]
    assert below and max(below) >= r.tf * (1 - opts.tf_tol) - 1e-12
    assert not solve_min_torque(cart, bc, max(below), options=opts, x0=r._x).success
    # asked without the bracket, it says so
    plain = solve_min_time(cart, bc, 6.0, options=opts, direct=False)
    assert plain.success and "not bracketed" in plain.message
    assert plain.tf >= r.tf * (1 - opts.tf_tol)


def test_screening_gives_the_unscreened_answer(return_setup):
    """Rows far from their limits left out of SLSQP (re-solved if one becomes active): same result."""
    client, bc = return_setup
    screened, full = PlannerOptions(), PlannerOptions(screen=-np.inf)
    a = solve_min_torque(client, bc, 4.5, options=screened, phase="return")
    b = solve_min_torque(client, bc, 4.5, options=full, phase="return")
    assert a.success and b.success, (a.message, b.message)
    assert a.objective == pytest.approx(b.objective, rel=1e-4)
    np.testing.assert_allclose(a.qa, b.qa, atol=1e-3)
    da = solve_min_time_direct(client, bc, 4.5, options=screened, phase="return")
    db = solve_min_time_direct(client, bc, 4.5, options=full, phase="return")
    assert da.success and db.success and da.tf == pytest.approx(db.tf, rel=1e-4)
    with pytest.raises(ep.ExcavatorPinError, match="screen"):
        PlannerOptions(screen=0.995)  # at or above 1 - margin it would drop rows at their limit


def test_screened_rows_that_become_active_are_put_back():
    """The direct formulation from a slow start: speed and force rows far below the screen at 12 s, binding
    at the minimum time. They must come back, and the answer must be the unscreened one."""
    from excavator_pin.planner import _slsqp_direct
    from excavator_pin.transcription import _initial_x, _Problem

    cart = _Cart(v_max=1.0)
    bc = BoundaryConditions(np.array([0.0]), np.array([4.0]))
    out = {}
    for screen in (0.7, -np.inf):
        opts = PlannerOptions(screen=screen)
        prob = _Problem(cart, bc, opts, opts.samples)
        x0 = _initial_x(prob, 12.0, None)
        if screen > 0:
            assert np.sum(prob.evaluate(x0, 12.0, False)["ratio"] >= screen) == 0  # all but the largest left out
        res = _slsqp_direct(prob, np.concatenate([x0, [12.0]]), 12.0, opts)
        assert res.success, res.message
        ratio = prob.evaluate(res.x[:-1], res.x[-1], False)["ratio"]
        assert np.max(ratio) <= 1.0 - opts.margin + 1e-6  # every row, the ones left out at first too
        out[screen] = res
    assert out[0.7].rows[0] < out[0.7].rows[1] and out[0.7].rounds >= 2
    assert out[0.7].x[-1] == pytest.approx(out[-np.inf].x[-1], rel=1e-4)
    assert cart.bang_bang(4.0) < out[0.7].x[-1] < 12.0


def test_blas_runs_single_threaded_during_a_solve_and_is_restored():
    from threadpoolctl import threadpool_info

    def blas():
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    before = blas()
    seen: list[int] = []
    cart = _Cart(threads=seen)
    bc = BoundaryConditions(np.array([0.0]), np.array([2.0]))
    assert solve_min_torque(cart, bc, 4.0).success
    assert seen and set(seen) == {1}
    assert blas() == before
    seen.clear()
    solve_min_torque(cart, bc, 4.0, options=PlannerOptions(blas_threads=0))
    assert max(seen) == max(before)  # 0: the process setting is left alone


def test_truck_behind_the_machine_is_not_given_up_at_a_local_failure(model):
    """Issue 11: with the truck behind (swing 3.14 rad) the old search reported an 8.343 s lift as minimal;
    a 6.165 s one exists (direct formulation, dense re-check). The bracketed search must find it."""
    start = pose(model, 4.9, 1.1, 2.95)
    end = pose(model, 5.8, 3.8, -2.7, 3.14)
    truck = Truck(swing=3.14, distance=6.0)
    payload = model.bucket.capacity * PRESETS["loam"].gamma
    client = ExcavatorPhaseClient(
        model, "lift", payload=payload, limits=Limits(clearance=0.05), truck=truck, hydraulics="table1"
    )
    opts = PlannerOptions(control_points=10)
    r = solve_min_time(client, BoundaryConditions(start, end), 7.0, options=opts, phase="lift")
    assert r.success, r.message
    assert r.tf < 0.8 * 8.343
    assert max(r.constraint_ratios.values()) <= 1.0 + 1e-3 and r.active_constraints


def test_the_default_dig_is_bracketed_by_the_shorter_of_two_direct_minima(model):
    """The shipped cycle's dig (circuit hydraulics): the direct formulation from the script's 4.0 s stops at
    a local minimum; from the cold start time-scaled to COLD_DIRECT x that it reaches a shorter one. The line
    search is never longer than either, brackets with the shorter, and proves the duration tf_tol below it
    infeasible from both direct trajectories (the cold start is covered by the second direct solve)."""
    import excavator_pin.search as se
    from excavator_pin.cycle import load_script, phase_client

    script = load_script(model)
    spec = script.phases[0]
    client = phase_client(model, spec.name, script, spec.start, spec.end, limits=spec.limits)
    guess = np.vstack([spec.start, spec.via, spec.end])
    bc, opts = BoundaryConditions(spec.start, spec.end), script.options
    first = solve_min_time_direct(client, bc, spec.tf, options=opts, guess=guess, phase="dig")
    cold = solve_min_time_direct(client, bc, se.COLD_DIRECT * first.tf, options=opts, guess=guess, phase="dig")
    assert first.success and cold.success, (first.message, cold.message)
    r = solve_min_time(client, bc, spec.tf, options=opts, guess=guess, phase="dig", direct=first)
    assert r.success and r.mode == "min-time", r.message
    assert r.tf <= min(first.tf, cold.tf) * (1 + 1e-9)
    assert r.evaluations[:2] == [(first.tf, True), (cold.tf, True)]
    below = [tf for tf, ok in r.evaluations if not ok]
    assert below and max(below) >= r.tf * (1 - opts.tf_tol) * (1 - 1e-9)
    starts = r.message.split("no feasible trajectory found at ")[1].split(";")[0].split(" s from ")[1]
    names = {"the direct formulation's trajectory", "the direct formulation's trajectory from the cold start"}
    assert "the direct formulation's trajectory" in starts.split(", ") and set(starts.split(", ")) <= names
    if cold.tf < first.tf * (1 - opts.tf_tol):  # the shipped machine at this commit: 2.287 s against 2.343 s
        assert "local minimum" in r.message and "from the cold start at" in r.message
    assert max(r.constraint_ratios.values()) <= 1.0 + 1e-3 and r.active_constraints
