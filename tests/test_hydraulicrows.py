"""The phase client's hydraulic rows (hydraulicrows.py): the Table-1 rows' exact piecewise forms, the circuit
model's rows and reserve, their gradients through the transcription, a plan under each model."""

from __future__ import annotations

import numpy as np
import pytest

import excavator_pin as ep
from excavator_pin.constraints import ExcavatorPhaseClient, Limits
from excavator_pin.hydraulics import pump_flows, total_power


def test_sign_combinations_equal_total_flow_and_power(model, rng):
    client = ExcavatorPhaseClient(model, "return", hydraulics="table1")
    qa = np.tile(model.qa_mid, (40, 1))
    v = rng.normal(size=(40, 4)) * [0.4, 0.1, 0.1, 0.1]
    ev = client.evaluate(qa, v, rng.normal(size=(40, 4)) * 0.2, False)
    cons = {c.name: c for c in ev.constraints}
    L = client.limits
    np.testing.assert_allclose(
        cons["total_flow"].ratio.max(axis=1) * L.max_total_flow, pump_flows(model, v).sum(axis=1)
    )
    # the empty subset is left out, so the max is the positive part of the sum of positive powers
    np.testing.assert_allclose(
        np.maximum(cons["power"].ratio.max(axis=1), 0.0) * L.power_limit, total_power(ev.tau, v), rtol=1e-12, atol=1e-9
    )
    heads = np.array([c.head_area for c in model.cylinders])
    np.testing.assert_allclose(cons["pressure"].ratio[:, :3] * L.relief_pressure * heads, ev.tau[:, 1:])


# ----------------------------------------------------------------------------------------------
# the circuit model's rows in the planner ([hydraulics] model = "circuit")
# ----------------------------------------------------------------------------------------------
def test_hydraulics_model_selects_the_rows(model, rng):
    from excavator_pin.circuit import circuit_constraints, table1_constraints
    from excavator_pin.circuitspec import hydraulics_model

    q = np.tile(model.qa_mid, (6, 1))
    v, a = rng.normal(size=(6, 4)) * [0.4, 0.1, 0.1, 0.1], rng.normal(size=(6, 4)) * 0.2
    default = ExcavatorPhaseClient(model, "return")
    assert default.hydraulics == hydraulics_model(model)
    t1 = ExcavatorPhaseClient(model, "return", hydraulics="table1").evaluate(q, v, a, False)
    ci = ExcavatorPhaseClient(model, "return", hydraulics="circuit").evaluate(q, v, a, False)
    n1, nc = [c.name for c in t1.constraints], [c.name for c in ci.constraints]
    assert n1[:5] == ["pressure", "flow", "total_flow", "power", "swing_speed"]
    assert nc[:4] == ["pressure", "flow", "pump_torque", "swing_speed"]
    # table1: the client's rows are the circuit module's Table-1 rows (two writings of the paper's Table 1)
    ref = table1_constraints(model, t1.tau, v)
    mine = np.concatenate([c.ratio for c in t1.constraints[:5]], axis=1)
    np.testing.assert_allclose(mine, ref.ratios, rtol=1e-12, atol=1e-15)
    # circuit: every row of circuit_constraints, grouped by kind, with the cushion's qa
    cc = circuit_constraints(model, ci.tau, v, "power", qa=q, table1=False)
    for c in ci.constraints[:3]:
        kind = {"pump_torque": "torque"}.get(c.name, c.name)
        idx = [i for i, k in enumerate(cc.kinds) if k == kind]
        np.testing.assert_array_equal(c.ratio, cc.ratios[:, idx])
        assert c.labels == [cc.names[i] for i in idx]
    with pytest.raises(ep.ExcavatorPinError, match="hydraulics"):
        ExcavatorPhaseClient(model, "return", hydraulics="paper")
    with pytest.raises(ep.ExcavatorPinError, match="work mode"):
        ExcavatorPhaseClient(model, "return", hydraulics="circuit", work_mode="turbo")


def test_reserve_holds_pressures_and_pump_torque_at_a_fraction(model, rng):
    """Limits(reserve=r): the circuit's pressure and pump-torque rows (and their derivatives) are 1/r times the
    rows at r = 1 (the plan may use r of each limit); flows and the rest are unchanged; bad values refused."""
    from excavator_pin.constraints import Limits

    q = np.tile(model.qa_mid, (5, 1)) + rng.normal(size=(5, 4)) * [0.1, 0.05, 0.05, 0.05]
    v, a = rng.normal(size=(5, 4)) * [0.4, 0.1, 0.1, 0.1], rng.normal(size=(5, 4)) * 0.2
    full = ExcavatorPhaseClient(model, "return", hydraulics="circuit").evaluate(q, v, a, True)
    part = ExcavatorPhaseClient(model, "return", hydraulics="circuit", limits=Limits(reserve=0.8)).evaluate(
        q, v, a, True
    )
    for c1, c2 in zip(full.constraints, part.constraints):
        k = 1 / 0.8 if c1.name in ("pressure", "pump_torque") else 1.0
        np.testing.assert_allclose(c2.ratio, k * c1.ratio, rtol=1e-13, atol=0)
        for d in ("d_tau", "d_v", "d_q"):
            a1, a2 = getattr(c1, d), getattr(c2, d)
            if a1 is not None:
                np.testing.assert_allclose(a2, k * a1, rtol=1e-13, atol=0)
    for bad in (0.3, 1.2, float("nan")):
        with pytest.raises(ep.ExcavatorPinError, match="reserve"):
            Limits(reserve=bad)


def _problem_gradient_errors(prob, x, tf, h=1e-6):
    """Largest error of the constraint rows' gradient in the spline coefficients, each row relative to its scale."""
    e = prob.evaluate(x, tf)
    fd = np.empty((len(e["ratio"]), len(x)))
    for j in range(len(x)):
        d = np.zeros_like(x)
        d[j] = h
        fd[:, j] = (prob.evaluate(x + d, tf, False)["ratio"] - prob.evaluate(x - d, tf, False)["ratio"]) / (2 * h)
    scale = np.max(np.abs(fd), axis=1)
    keep = scale > 1e-6
    names = np.concatenate([[c.name] * c.ratio.size for c in e["ev"].constraints])
    return np.max(np.abs(e["dratio"] - fd), axis=1)[keep] / scale[keep], names[keep]


@pytest.mark.parametrize("phase", ["dig", "lift"])
def test_circuit_rows_gradients_through_the_transcription(model, rng, phase):
    """d ratio / d spline coefficients of the circuit's rows (chained through tau_a(q, q_dot, q_ddot), q_dot and q,
    the dig's path coupling included) against central finite differences."""
    from excavator_pin.planner import PlannerOptions
    from excavator_pin.spline import BoundaryConditions
    from excavator_pin.transcription import _initial_x, _Problem

    if phase == "dig":
        # a drag toward the machine from above the ground down to 0.5 m deep, swinging 0.3 -> 0.9 rad
        q0 = ep.inverse_bucket_pose(model, [7.5, 0.1, -1.8, 0.3])
        q1 = ep.inverse_bucket_pose(model, [5.0, -0.5, -2.5, 0.9])
        sm = ep.SoilModel.for_bucket(ep.PRESETS["loam"], ep.Terrain.flat(), model.bucket)
        client = ExcavatorPhaseClient(model, "dig", soil=sm, hydraulics="circuit")
    else:
        q0 = ep.inverse_bucket_pose(model, [6.5, 0.5, -2.2, 0.0])
        q1 = ep.inverse_bucket_pose(model, [5.8, 3.8, -2.7, 1.5708])
        client = ExcavatorPhaseClient(model, "lift", payload=2200.0, hydraulics="circuit")
    prob = _Problem(client, BoundaryConditions(q0, q1), PlannerOptions(control_points=7, rate_hull=0), 9)
    x = _initial_x(prob, 2.5, None) + 0.01 * rng.standard_normal(prob.nx)
    lo, hi = np.tile(client.q_lower, prob.nfree), np.tile(client.q_upper, prob.nfree)
    x = np.clip(x, lo + 1e-3, hi - 1e-3)
    # h = 1e-5: the circuit's smoothed corners (1 mm/s, 0.1 MPa) leave O(h^2) truncation far below the tolerance,
    # while h = 1e-6 / 1e-7 let round-off grow to 1e-5 / 1.7e-4 on rows whose sensitivity is small (measured)
    err, names = _problem_gradient_errors(prob, x, 2.5, h=1e-5)
    hyd = np.isin(names, ["pressure", "flow", "pump_torque"])
    assert hyd.sum() > 50
    assert np.max(err[hyd]) < 1e-5, names[hyd][np.argmax(err[hyd])]
    assert np.max(err) < 1e-5


@pytest.mark.parametrize("hydraulics", ["table1", "circuit"])
def test_plan_one_phase_with_each_hydraulics_model(model, hydraulics):
    """Minimum time of the return phase under each model: success on the dense re-check, above min_duration."""
    q0 = ep.inverse_bucket_pose(model, [5.8, 3.8, -1.3, 1.5708])
    q1 = ep.inverse_bucket_pose(model, [7.6, 0.3, -1.75, 0.0])
    client = ExcavatorPhaseClient(model, "return", hydraulics=hydraulics, limits=Limits(clearance=0.05))
    res = ep.solve_min_time_direct(client, ep.BoundaryConditions(q0, q1), 4.5, phase="return")
    assert res.success, res.message
    assert client.min_duration(q0, q1) < res.tf
    names = set(res.constraint_ratios)
    assert ("pump_torque" in names) == (hydraulics == "circuit") and ("total_flow" in names) == (hydraulics == "table1")
    # the circuit's own steady state along the plan keeps every row within its limit (independent of the client)
    if hydraulics == "circuit":
        from excavator_pin.circuit import circuit_state

        st = circuit_state(model, res.tau_a, res.qa_dot, "power", res.qa)
        assert np.max(st.ratios) <= 1.0 + 1e-3
