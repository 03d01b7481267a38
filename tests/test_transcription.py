"""The discretised problem: rate rows on the hull (found by a probe), added samples, their derivatives."""

from __future__ import annotations

import numpy as np
import pytest

import excavator_pin as ep
from excavator_pin.constraints import ExcavatorPhaseClient, Limits
from excavator_pin.planner import PlannerOptions
from excavator_pin.problem import Constraint, Evaluation
from excavator_pin.spline import BoundaryConditions, SplineTrajectory
from excavator_pin.transcription import _initial_x, _Problem, _rate_linear


def pose(model, x, z, a, s=0.0):
    return ep.inverse_bucket_pose(model, [x, z, a, s])


@pytest.fixture(scope="module")
def return_setup(model):
    q0, q1 = pose(model, 5.8, 3.8, -1.3, 1.5708), pose(model, 7.6, 0.3, -1.75)
    client = ExcavatorPhaseClient(model, "return", limits=Limits(clearance=0.05), hydraulics="table1")
    return client, BoundaryConditions(q0, q1)


class _Rates:
    """A one-coordinate client: a linear rate row, a nonlinear one (v^2) and one that depends on q."""

    na = 1
    tau_max = np.array([1.0])
    q_lower, q_upper = np.array([-10.0]), np.array([10.0])

    def evaluate(self, q, v, a, derivatives):
        M = len(q)
        one = np.ones((M, 1, 1))
        return Evaluation(
            a.copy(),
            np.zeros((M, 1, 1)),
            np.zeros((M, 1, 1)),
            one,
            None,
            [
                Constraint("speed", np.hstack([v, -v]) / 2.0, d_v=np.concatenate([one, -one], 1) / 2.0),
                Constraint("square", v**2, d_v=(2 * v)[:, :, None]),
                Constraint("mixed", v * q, d_v=q[:, :, None], d_q=v[:, :, None]),
            ],
        )


def test_the_probe_finds_the_fixed_combinations_of_rates_only(return_setup):
    client, bc = return_setup
    names, lin = _rate_linear(client, bc)
    assert sorted(names[i] for i in lin) == ["flow", "swing_speed", "total_flow"]
    # K is the client's own rate coefficient (the total flow: 16 sign combinations of the 4 rates)
    K = lin[names.index("total_flow")]
    assert K.shape == (16, 4)
    Q = np.vstack([bc.q0, bc.q1])
    V = np.array([[0.1, -0.02, 0.03, -0.01], [-0.2, 0.01, -0.02, 0.04]])
    ev = client.evaluate(Q, V, np.zeros_like(V), False)
    np.testing.assert_allclose(ev.constraints[names.index("total_flow")].ratio, V @ K.T, rtol=1e-12)
    assert _rate_linear(client, bc) is _rate_linear(client, bc)  # probed once per client
    cart = _Rates()
    names, lin = _rate_linear(cart, BoundaryConditions(np.array([0.0]), np.array([1.0])))
    assert [names[i] for i in lin] == ["speed"]


def test_rate_rows_on_the_hull_bound_the_dense_curve_and_have_exact_derivatives(return_setup, rng):
    """For random trajectories the hull rows are above the sampled rows everywhere (so a solution that holds
    them cannot fail the re-check on them), and their derivatives match central differences."""
    client, bc = return_setup
    opts = PlannerOptions(control_points=10)
    prob = _Problem(client, bc, opts, opts.samples)
    names, lin, _ = prob._hull_rows()
    dense = _Problem(client, bc, PlannerOptions(control_points=10, rate_hull=0), 601)
    x0, tf = _initial_x(prob, 4.5, None), 4.5
    for _ in range(3):
        x = x0 + 0.05 * rng.normal(size=x0.shape)
        e, d = prob.evaluate(x, tf), dense.evaluate(x, tf, False)
        for name, a, b in e["slices"]:
            if names.index(name) not in lin:
                continue
            lo, hi = next((a2, b2) for n2, a2, b2 in d["slices"] if n2 == name)
            hull = e["ratio"][a:b].max() / (1.0 - opts.margin)  # scaled so that every row has the limit 1 - margin
            assert d["ratio"][lo:hi].max() <= hull + 1e-12
            assert hull <= d["ratio"][lo:hi].max() + 0.05  # and not far above it (8 pieces per knot interval)
    h = 1e-6
    rows = np.concatenate([np.arange(a, b) for n, a, b in e["slices"] if names.index(n) in lin])
    fd = np.empty((len(rows), len(x)))
    for j in range(len(x)):
        dx = np.zeros_like(x)
        dx[j] = h
        fd[:, j] = (
            prob.evaluate(x + dx, tf, False)["ratio"][rows] - prob.evaluate(x - dx, tf, False)["ratio"][rows]
        ) / (2 * h)
    np.testing.assert_allclose(e["dratio"][rows], fd, rtol=1e-6, atol=1e-8)
    fd_tf = (prob.evaluate(x, tf + h, False)["ratio"][rows] - prob.evaluate(x, tf - h, False)["ratio"][rows]) / (2 * h)
    np.testing.assert_allclose(e["dratio_dtf"][rows], fd_tf, rtol=1e-6, atol=1e-8)


def test_without_the_hull_the_rows_are_the_clients(return_setup):
    client, bc = return_setup
    opts = PlannerOptions(rate_hull=0)
    prob = _Problem(client, bc, opts, opts.samples)
    e = prob.evaluate(_initial_x(prob, 4.5, None), 4.5, False)
    np.testing.assert_array_equal(e["ratio"], np.concatenate([c.ratio.reshape(-1) for c in e["ev"].constraints]))
    with pytest.raises(ep.ExcavatorPinError, match="rate_hull"):
        PlannerOptions(rate_hull=-1)


def test_added_samples_carry_constraints_but_not_the_objective(return_setup):
    """Samples added to the uniform grid (where a re-check failed) are constrained like the others, with zero
    quadrature weight: the objective is the uniform grid's."""
    client, bc = return_setup
    opts = PlannerOptions()
    plain = _Problem(client, bc, opts, opts.samples)
    extra = np.array([0.3123, 0.5, 0.6139, 0.6139 + 1e-12, 1.0])  # 0.5 is a grid sample, 1.0 an end: dropped
    more = _Problem(client, bc, opts, opts.samples, extra)
    np.testing.assert_allclose(more.extra, [0.3123, 0.6139])
    assert more.M == opts.samples + 2 and more.M_uniform == opts.samples
    assert np.all(np.diff(more.basis.s) > 0) and more.w.sum() == pytest.approx(1.0)
    x = _initial_x(plain, 4.5, None)
    a, b = plain.evaluate(x, 4.5, False), more.evaluate(x, 4.5, False)
    assert b["J"] == pytest.approx(a["J"], rel=1e-12)
    added = np.flatnonzero(np.isin(more.basis.s, more.extra))
    q, v, _ = SplineTrajectory(more.basis.knots, opts.degree, b["C"], 4.5).evaluate(4.5 * more.extra)
    np.testing.assert_allclose(b["Q"][added], q, atol=1e-12)
    np.testing.assert_allclose(b["V"][added], v, atol=1e-12)
    assert len(b["ratio"]) > len(a["ratio"])


def test_the_chain_rule_runs_when_asked_and_gives_the_eager_numbers(return_setup, monkeypatch):
    """Derivatives of an evaluation are carried to the decision variables on first access only (SLSQP asks at
    accepted points, not at rejected trials), with the same numbers as computing them at once, and for the
    rows selected when it was evaluated."""
    client, bc = return_setup
    opts = PlannerOptions()
    prob = _Problem(client, bc, opts, opts.samples)
    x = _initial_x(prob, 4.5, None)
    rows = np.flatnonzero(prob.evaluate(x, 4.5, False)["ratio"] >= 0.3)
    prob.select(rows)
    calls = []
    original = _Problem._derivatives
    monkeypatch.setattr(_Problem, "_derivatives", lambda self, *a: calls.append(1) or original(self, *a))
    e = prob.evaluate(x, 4.5, True)
    assert not calls and "dJ" not in e  # nothing carried yet
    prob.select(None)  # a later selection does not change what this evaluation's rows are
    eager = dict(e)
    original(prob, eager, e["ev"], 4.5, e["ev"].tau / client.tau_max)  # every row (the selection now)
    assert e["dratio"].shape == (len(rows), prob.nx) and len(calls) == 1
    prob.select(rows)
    again = dict(e)
    original(prob, again, e["ev"], 4.5, e["ev"].tau / client.tau_max)
    for key in ("dJ", "dJ_dtf", "dratio", "dratio_dtf"):
        np.testing.assert_array_equal(e[key], again[key])
    assert eager["dratio"].shape == (len(e["ratio"]), prob.nx)
    e["dJ"], e["dratio_dtf"]  # computed once
    assert len(calls) == 1
    with pytest.raises(KeyError):
        e["no such entry"]


def test_a_new_row_selection_keeps_the_last_evaluations_values(return_setup):
    """select() drops the derivatives of the old rows but keeps the values: the re-check's value-only evaluation at
    the solver's last point costs no client evaluation and returns the same ratios; derivatives there are
    computed again, for the new rows."""
    client, bc = return_setup
    opts = PlannerOptions(samples=21)
    prob = _Problem(client, bc, opts, opts.samples)
    x = _initial_x(prob, 3.0, None)
    prob.select(np.arange(5))
    e = prob.evaluate(x, 3.0, True)
    assert e["dratio"].shape[0] == 5
    n, nd = prob.n_evals, prob.n_derivative_evals
    prob.select(None)
    v = prob.evaluate(x, 3.0, False)
    assert prob.n_evals == n and np.array_equal(v["ratio"], e["ratio"])
    d = prob.evaluate(x, 3.0, True)
    assert prob.n_evals == n + 1 and prob.n_derivative_evals == nd + 1
    assert d["dratio"].shape[0] == d["ratio"].size and np.array_equal(d["ratio"], e["ratio"])
    assert prob.evaluate(x, 3.1, False)["ratio"].size == e["ratio"].size and prob.n_evals == n + 2
