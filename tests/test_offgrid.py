"""Rows off the sample grid: the interpolation stencil between samples and the truck rows between samples."""

from __future__ import annotations

import numpy as np
import pytest

import excavator_pin as ep
from excavator_pin import offgrid
from excavator_pin.constraints import ExcavatorPhaseClient
from excavator_pin.offgrid import between_stencil
from excavator_pin.planner import PlannerOptions
from excavator_pin.spline import BoundaryConditions
from excavator_pin.transcription import _initial_x, _Problem
from excavator_pin.truck import Truck


def pose(model, x, z, a, s=0.0):
    return ep.inverse_bucket_pose(model, [x, z, a, s])


@pytest.fixture(scope="module")
def lift_setup(model):
    # the default cycle's lift: from the dig's end over the truck's edge to the dump pose
    q0, q1 = pose(model, 4.9, 1.1, 2.95), pose(model, 5.8, 3.8, -2.7, 1.5708)
    client = ExcavatorPhaseClient(model, "lift", payload=2000.0, truck=Truck(), hydraulics="table1")
    return client, BoundaryConditions(q0, q1)


@pytest.mark.parametrize("extra", [None, np.array([0.1234, 0.55, 0.5571, 0.93])])
def test_the_stencil_takes_the_dense_points_between_samples_and_reproduces_cubics(rng, extra):
    s = np.linspace(0.0, 1.0, 11)
    if extra is not None:
        s = np.sort(np.concatenate([s, extra]))
    dense = np.linspace(0.0, 1.0, 51)
    t, idx, w, W = between_stencil(s, dense)
    # every dense point that is not a sample, and no other
    on_sample = np.min(np.abs(dense[:, None] - s[None, :]), axis=1) < 1e-12
    assert np.array_equal(t, dense[~on_sample])
    # four consecutive samples around each point's interval
    assert idx.shape == (t.size, 4) and np.all(np.diff(idx, axis=1) == 1)
    assert np.all((s[idx[:, 0]] < t) & (t < s[idx[:, -1]]))
    # Lagrange weights: a cubic is reproduced exactly, the matrix form is the same
    c = rng.standard_normal(4)
    f = np.polyval(c, s)
    assert np.allclose(np.sum(w * f[idx], axis=1), np.polyval(c, t), atol=1e-12)
    assert np.allclose(W @ f, np.polyval(c, t), atol=1e-12)
    assert np.allclose(W.sum(axis=1), 1.0)


def test_truck_rows_between_samples_at_the_samples_are_the_truck_rows(model, lift_setup, rng):
    # independent route: interpolating at the samples themselves (W = I) must give the client's own
    # 'truck' constraint, values and position derivatives
    client, bc = lift_setup
    prob = _Problem(client, bc, PlannerOptions(), 21)
    x = _initial_x(prob, 5.5, None) + 0.01 * rng.standard_normal(prob.nx)
    Q, V, A = prob.samples_of(prob.controls(x, 5.5), 5.5)
    ev = client.evaluate(Q, V, A, True)
    truck = next(c for c in ev.constraints if c.name == "truck")
    (b,) = ev.between(np.eye(len(Q)), True)
    assert b.name == "truck" and b.labels == truck.labels
    assert np.allclose(b.ratio, truck.ratio, rtol=0, atol=1e-12)
    d_q = np.einsum("pkf,pkfa->pka", b.d_point, b.d_feature)
    assert np.allclose(d_q, truck.d_q, rtol=1e-10, atol=1e-12)
    (v,) = ev.between(np.eye(len(Q)), False)
    assert v.d_point is None and np.array_equal(v.ratio, b.ratio)


def test_truck_rows_between_samples_follow_the_dense_curve(model, lift_setup, rng):
    client, bc = lift_setup
    opts = PlannerOptions()
    prob = _Problem(client, bc, opts, 31)
    x = _initial_x(prob, 5.5, None) + 0.01 * rng.standard_normal(prob.nx)
    e = prob.evaluate(x, 5.5, False)
    name, a, b = e["slices"][-1]
    assert name == "truck" and b > a
    t = prob._between()[0]
    dense = _Problem(client, bc, opts, opts.dense_factor * 30 + 1)
    ev = client.evaluate(*dense.samples_of(prob.controls(x, 5.5), 5.5), False)
    exact = next(c for c in ev.constraints if c.name == "truck").ratio
    at = np.round(t * (dense.M - 1)).astype(int)
    assert np.allclose(dense.basis.s[at], t)
    between = e["ratio"][a:b].reshape(t.size, -1) / prob._between_scale()
    # cubic interpolation of the outline between samples: well below the margin (0.01 m)
    assert np.max(np.abs(between - exact[at])) < 2e-3


def test_between_rows_derivatives_against_finite_differences(model, lift_setup, rng):
    client, bc = lift_setup
    prob = _Problem(client, bc, PlannerOptions(), 15, np.array([0.41, 0.4321]))  # with added samples
    x = _initial_x(prob, 5.5, None) + 0.01 * rng.standard_normal(prob.nx)
    e = prob.evaluate(x, 5.5, True)
    _, a, b = e["slices"][-1]
    D = e["dratio"][a:b]
    assert np.any(D != 0)
    h = 1e-6
    fd = np.zeros_like(D)
    for i in range(prob.nx):
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        fd[:, i] = (prob.evaluate(xp, 5.5, False)["ratio"][a:b] - prob.evaluate(xm, 5.5, False)["ratio"][a:b]) / (2 * h)
    assert np.max(np.abs(D - fd)) < 1e-6 * max(1.0, np.max(np.abs(D)))
    assert np.all(e["dratio_dtf"][a:b] == 0)


def test_without_between_rows_the_rows_are_the_clients(lift_setup, monkeypatch):
    client, bc = lift_setup
    prob = _Problem(client, bc, PlannerOptions(), 11)
    x = _initial_x(prob, 5.5, None)
    with_rows = prob.evaluate(x, 5.5, False)
    monkeypatch.setattr(offgrid, "BETWEEN_ROWS", False)
    plain = _Problem(client, bc, PlannerOptions(), 11)
    e = plain.evaluate(x, 5.5, False)
    assert [n for n, _, _ in e["slices"]] == [c.name for c in e["ev"].constraints]
    # the same rows, then the truck's between the samples (10 intervals x 4 re-check points x 8 outline points)
    n = e["ratio"].size
    assert np.array_equal(with_rows["ratio"][:n], e["ratio"])
    assert with_rows["slices"][-1] == ("truck", n, n + 40 * 8)


def test_a_lift_over_the_truck_keeps_the_margin_on_the_dense_grid(lift_setup):
    # the rows between samples are the re-check grid's points: the truck holds there at 1 - margin,
    # so the solve needs no samples added for it
    client, bc = lift_setup
    r = ep.solve_min_torque(client, bc, 5.5)
    assert r.success, r.message
    assert r.constraint_ratios["truck"] <= 1.0 - PlannerOptions().margin + 1e-3
    assert "truck" in r.active_constraints or r.constraint_ratios["truck"] < 0.98


def test_sharp_rows_are_those_in_the_trucks_band(model, lift_setup, rng):
    # at the samples themselves (W = I) the sharp rows are the outline points where the clearance blends
    # between "over the box" and "away" (0 < I < 1; I = dc/dz of the truck clearance)
    client, bc = lift_setup
    prob = _Problem(client, bc, PlannerOptions(), 21)
    x = _initial_x(prob, 5.5, None) + 0.01 * rng.standard_normal(prob.nx)
    Q, V, A = prob.samples_of(prob.controls(x, 5.5), 5.5)
    ev = client.evaluate(Q, V, A, True)
    (b,) = ev.between(np.eye(len(Q)), True)
    # the blend I (0 over nothing, 1 over the box) is dc/dz: sharp exactly where it is strictly between
    blend = -b.d_point[..., 1]
    assert np.array_equal(b.sharp, (blend > 0) & (blend < 1))
    assert b.sharp.any() and not b.sharp.all()
    W = prob._between()[3]
    (bw,) = ev.between(W, False)
    assert bw.sharp.shape == bw.ratio.shape
    # a sharp sample makes every point interpolated from it sharp
    sample_sharp = b.sharp
    from_sharp = (W != 0) @ sample_sharp.astype(int) > 0
    assert np.all(bw.sharp[from_sharp])
    # and the transcription marks the other rows between samples as smooth (screening may leave them out)
    e = prob.evaluate(x, 5.5, False)
    _, a, end = e["slices"][-1]
    assert e["smooth"] is not None and not e["smooth"][:a].any()
    assert np.array_equal(e["smooth"][a:end], ~bw.sharp.reshape(-1))
