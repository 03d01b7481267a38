"""The phase client (constraints.py): limits, the world terrain's clearance and dig depth, the dig's payload,
the outline kernel. Its hydraulic rows are tested in test_hydraulicrows.py."""

from __future__ import annotations

import numpy as np
import pytest

import excavator_pin as ep
from excavator_pin.constraints import ExcavatorPhaseClient, Limits
from excavator_pin.planner import PlannerOptions


def test_limits_validation(model):
    for bad in ({"power_limit": 0.0}, {"relief_pressure": -1.0}, {"min_volume": 0.0}, {"max_total_flow": float("nan")}):
        with pytest.raises(ep.ExcavatorPinError, match="expected a finite positive"):
            Limits(**bad)
    with pytest.raises(ep.ExcavatorPinError, match="clearance"):
        Limits(clearance=-0.1)
    r = Limits(power_limit=100e3).resolved(model)
    assert r.power_limit == 100e3 and r.relief_pressure == model.hydraulics.relief_pressure


def test_planner_options_validation():
    for bad in ({"dense_factor": 0}, {"dense_factor": 1}, {"samples": 1}, {"margin": -0.1}, {"degree": 3}, {"ftol": 0}):
        with pytest.raises(ep.ExcavatorPinError, match="planner options out of range"):
            PlannerOptions(**bad)


def test_min_duration_is_a_lower_bound(model):
    q0 = ep.inverse_bucket_pose(model, [5.8, 3.8, -1.3, 1.5708])
    q1 = ep.inverse_bucket_pose(model, [7.6, 0.3, -1.75, 0.0])
    client = ExcavatorPhaseClient(model, "return")
    bound = client.min_duration(q0, q1)
    res = ep.solve_min_time(client, ep.BoundaryConditions(q0, q1), 4.5)
    assert res.success and bound < res.tf


# ----------------------------------------------------------------------------------------------
# the world-fixed terrain in the clearance and the dig
# ----------------------------------------------------------------------------------------------
def _world_outline(model, qa):
    """Bucket outline (K, 3) in world coordinates from Pinocchio's placement of the bucket frame."""
    import pinocchio as pin

    pin.framesForwardKinematics(model.pin_model, model.pin_data, ep.close_loops(model, qa))
    M = model.pin_data.oMf[model.bucket_frame]
    o = np.asarray(model.bucket.outline)
    return (M.rotation @ np.column_stack([o[:, 0], np.zeros(len(o)), o[:, 1]]).T).T + M.translation


def _terrains():
    gx, gy = np.linspace(-12.0, 12.0, 13), np.linspace(-12.0, 12.0, 11)
    X, Y = np.meshgrid(gx, gy)
    Z = 0.08 * X + 0.03 * Y + 0.4 * np.sin(0.3 * X) * np.cos(0.25 * Y)
    return [ep.TerrainGrid(gx, gy, Z), ep.Terrain([[-20.0, -1.6], [0.0, 0.0], [20.0, 1.6]], direction=0.4)]


def test_clearance_is_measured_from_the_world_surface_at_the_actual_swing(model):
    slope = ep.Terrain([[-30.0, -3.0], [30.0, 3.0]])  # uphill in front, downhill behind
    arm = ep.inverse_bucket_pose(model, [6.0, 1.5, -2.0, 0.0])
    qa = np.array([arm, arm, arm])
    qa[:, 0] = [0.0, np.pi / 2, np.pi]
    client = ExcavatorPhaseClient(model, "lift", terrain=slope, payload=1000.0, limits=Limits(clearance=0.05))
    ev = client.evaluate(qa, np.zeros((3, 4)), np.zeros((3, 4)), False)
    clear = ev.extra["clearance"]
    for k in range(3):  # independent route: the outline in world coordinates against z(x, y)
        W = _world_outline(model, qa[k])
        np.testing.assert_allclose(clear[k], W[:, 2] - slope.surface(W[:, 0], W[:, 1])[0], atol=1e-9)
    # the same arm pose: 0.6 m less clearance over the uphill in front than to the side, 0.6 m more behind
    r = _world_outline(model, arm)[:, 0]
    np.testing.assert_allclose(clear[1] - clear[0], 0.1 * r, atol=1e-9)
    np.testing.assert_allclose(clear[2] - clear[1], 0.1 * r, atol=1e-9)
    assert clear[0].min() + 0.5 < clear[1].min() < clear[2].min() - 0.5


@pytest.mark.parametrize("phase", ["dig", "lift"])
def test_world_terrain_derivatives_against_finite_differences(model, rng, phase):
    """Efforts (with the path coupling through the swept volume), clearance and swept volume, by FD in qa."""
    M = 7
    for terrain in _terrains():
        lift = 0.0 if phase == "dig" else 2.5
        poses = zip(
            np.linspace(7.5, 5.0, M),
            np.linspace(0.1, -0.4, M) + lift,
            np.linspace(-1.8, -2.5, M),
            np.linspace(0.3, 0.9, M),
        )
        q = np.array([ep.inverse_bucket_pose(model, list(p)) for p in poses])
        v, a = rng.normal(size=(M, 4)) * 0.1, rng.normal(size=(M, 4)) * 0.1
        soil = ep.SoilModel.for_bucket(ep.PRESETS["loam"], terrain, model.bucket) if phase == "dig" else None
        client = ExcavatorPhaseClient(model, phase, terrain=terrain, soil=soil, payload=0.0 if soil else 1000.0)
        ev = client.evaluate(q, v, a, True)
        cons = {c.name: c for c in ev.constraints}
        name = "soil_volume" if phase == "dig" else "clearance"
        h = 1e-6
        worst_tau = worst_con = 0.0
        for j in range(M):
            for k in range(4):
                qp, qm = q.copy(), q.copy()
                qp[j, k] += h
                qm[j, k] -= h
                ep_, em = client.evaluate(qp, v, a, False), client.evaluate(qm, v, a, False)
                fd = (ep_.tau - em.tau) / (2 * h)
                an = np.zeros_like(fd)
                an[j] += ev.dtau_dq[j, :, k]
                if ev.dtau_dQ is not None:
                    an += ev.dtau_dQ[:, :, j, k]
                worst_tau = max(worst_tau, np.abs(fd - an).max() / max(np.abs(fd).max(), 1.0))
                cp = next(c for c in ep_.constraints if c.name == name)
                cm = next(c for c in em.constraints if c.name == name)
                fdc = (cp.ratio - cm.ratio) / (2 * h)
                c = cons[name]
                if c.is_global:
                    anc = c.d_Q[:, j, k]
                else:
                    anc = np.zeros_like(fdc)
                    anc[j] = c.d_q[j, :, k]
                worst_con = max(worst_con, np.abs(fdc - anc).max())
        assert worst_tau < 1e-6, (type(terrain).__name__, phase)
        assert worst_con < 1e-6, (type(terrain).__name__, phase)
        # the swing column really carries terrain terms here
        if phase == "lift":
            assert np.abs(cons["clearance"].d_q[:, :, 0]).max() > 0.05
        else:
            assert np.abs(cons["soil_volume"].d_Q[0, :, 0]).max() > 1e-3


def test_dig_depth_limit_is_the_outline_depth_below_the_world_surface(model, rng):
    """max_dig_depth: the dig's row is each outline point's depth under z(x, y) / the limit (independent
    route: the outline in world coordinates), with d_q by finite differences; no row without the limit."""
    terrain = _terrains()[-1]
    q = _dig_path(model)
    v, a = rng.normal(size=(7, 4)) * 0.1, rng.normal(size=(7, 4)) * 0.1
    sm = ep.SoilModel.for_bucket(ep.PRESETS["loam"], terrain, model.bucket)
    client = ExcavatorPhaseClient(model, "dig", terrain=terrain, soil=sm, limits=Limits(max_dig_depth=0.4))
    ev = client.evaluate(q, v, a, True)
    row = next(c for c in ev.constraints if c.name == "dig_depth")
    for k in range(len(q)):
        W = _world_outline(model, q[k])
        np.testing.assert_allclose(row.ratio[k] * 0.4, terrain.surface(W[:, 0], W[:, 1])[0] - W[:, 2], atol=1e-9)
    assert row.ratio.max() > 1.0  # the path goes 0.9 m down
    assert row.excess(row.ratio.max(), 0) == pytest.approx(0.4 * (row.ratio.max() - 1.0))
    h = 1e-6
    for k in range(4):
        qp, qm = q.copy(), q.copy()
        qp[:, k] += h
        qm[:, k] -= h
        rp = next(c for c in client.evaluate(qp, v, a, False).constraints if c.name == "dig_depth").ratio
        rm = next(c for c in client.evaluate(qm, v, a, False).constraints if c.name == "dig_depth").ratio
        np.testing.assert_allclose((rp - rm) / (2 * h), row.d_q[:, :, k], atol=1e-6)
    plain = ExcavatorPhaseClient(model, "dig", terrain=terrain, soil=sm)
    assert "dig_depth" not in {c.name for c in plain.evaluate(q, v, a, False).constraints}
    with pytest.raises(ep.ExcavatorPinError, match="max_dig_depth"):
        Limits(max_dig_depth=-0.1)


# ----------------------------------------------------------------------------------------------
# the bucket fills during the dig
# ----------------------------------------------------------------------------------------------
def _dig_path(model, M=7, z_end=-0.9, x=(7.5, 5.0), z0=0.1):
    """A drag toward the machine from above the ground down to z_end (m), swinging 0.3 -> 0.9 rad."""
    poses = zip(np.linspace(*x, M), np.linspace(z0, z_end, M), np.linspace(-1.8, -2.5, M), np.linspace(0.3, 0.9, M))
    return np.array([ep.inverse_bucket_pose(model, list(p)) for p in poses])


def _dig_clients(model, terrain, soil="loam"):
    sm = ep.SoilModel.for_bucket(ep.PRESETS[soil], terrain, model.bucket)
    return sm, ExcavatorPhaseClient(model, "dig", soil=sm), ExcavatorPhaseClient(model, "dig", soil=sm, dig_fill=False)


def test_dig_payload_is_the_soil_swept_so_far(model):
    sm, fill, paper = _dig_clients(model, ep.Terrain.flat())
    q = _dig_path(model)
    zero = np.zeros_like(q)
    ev, ev0 = fill.evaluate(q, zero, zero, False), paper.evaluate(q, zero, zero, False)
    # independent route: the swept volume of the bucket tip path from Pinocchio's kinematics, capped, x density
    tips = np.array([[p.x, p.z] for p in (ep.bucket_pose(model, qk) for qk in q)])
    Vs = ep.swept_volume(sm.terrain, sm.width, tips, swing=q[:, 0])
    np.testing.assert_allclose(ev.extra["swept_volume"], Vs, rtol=1e-12, atol=1e-12)
    cap = model.bucket.capacity
    np.testing.assert_allclose(ev.extra["payload"], sm.params.gamma * np.clip(Vs, 0.0, cap), rtol=1e-12)
    assert ev.extra["payload"][0] == 0.0 and Vs[-1] > cap and np.sum((Vs > 0) & (Vs < cap)) >= 4
    np.testing.assert_array_equal(ev0.extra["payload"], 0.0)  # the paper's dig
    # the soil force: the paper's surcharges the FEE's wedge with the whole swept volume; the filling dig's only
    # with the swept volume beyond the capacity (the rest is the payload: the soil counted once)
    states = ep.inverse_dynamics_trajectory(model, q, zero, zero).bucket_state
    np.testing.assert_allclose(ev0.extra["tip_force"], sm.force(states, Vs, q[:, 0])[0], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(
        ev.extra["tip_force"], sm.filling(cap).force(states, Vs, q[:, 0])[0], rtol=1e-12, atol=1e-9
    )
    assert np.abs(ev.extra["tip_force"] - ev0.extra["tip_force"]).max() > 1e3


def test_dig_payload_statics_by_virtual_work(model):
    """At rest the payload's extra efforts are m g . d p_c / d qa, p_c the soil centroid (Pinocchio kinematics, FD)."""
    import pinocchio as pin

    sm, fill, _ = _dig_clients(model, ep.Terrain.flat())
    # the same soil force without the payload: the filling dig's (its surcharge is only the overflow)
    paper = ExcavatorPhaseClient(model, "dig", soil=sm.filling(model.bucket.capacity), dig_fill=False)
    q = _dig_path(model)
    zero = np.zeros_like(q)
    ev, ev0 = fill.evaluate(q, zero, zero, False), paper.evaluate(q, zero, zero, False)
    np.testing.assert_array_equal(ev.extra["tip_force"], ev0.extra["tip_force"])
    pm, pd = model.pin_model, model.pin_data
    c = np.asarray(model.bucket.soil_centroid, float)
    g = pm.gravity.linear

    def centroid(qa):
        pin.framesForwardKinematics(pm, pd, ep.close_loops(model, qa))
        return pd.oMf[model.bucket_frame].act(c)

    h = 1e-6
    for k in range(len(q)):
        J = np.column_stack([(centroid(q[k] + h * e) - centroid(q[k] - h * e)) / (2 * h) for e in np.eye(4)])
        expect = -ev.extra["payload"][k] * g @ J  # the actuators hold the soil's weight: tau = dU/dqa
        np.testing.assert_allclose(ev.tau[k] - ev0.tau[k], expect, rtol=1e-6, atol=1.0)
    assert np.abs(ev.tau[-1, 1] - ev0.tau[-1, 1]) > 1e4  # the full bucket weighs on the boom


@pytest.mark.parametrize("terrain", ["flat", "sloped"])
def test_dig_payload_derivatives_against_finite_differences(model, rng, terrain):
    """tau's total derivative (dtau_dq + the path coupling dtau_dQ, payload included) by central FD in every q[j, k].

    The sloped ground rises across the arm plane too, so the swept volume (and the payload) depend on the swing.
    """
    terr, z_end = (ep.Terrain.flat(), -0.9) if terrain == "flat" else (_terrains()[1], 0.0)
    _, fill, paper = _dig_clients(model, terr)
    M = 7
    q = _dig_path(model, M, z_end=z_end)
    v, a = rng.normal(size=(M, 4)) * 0.1, rng.normal(size=(M, 4)) * 0.1
    ev, ev0 = fill.evaluate(q, v, a, True), paper.evaluate(q, v, a, True)
    m, cap = ev.extra["payload"], model.bucket.capacity * fill.soil.params.gamma
    assert np.sum((m > 0) & (m < cap)) >= 3  # the payload's derivative is exercised
    h = 1e-6
    fd, an = np.zeros((M, 4, M, 4)), ev.dtau_dQ.copy()
    for j in range(M):
        an[j, :, j, :] += ev.dtau_dq[j]
        for k in range(4):
            qp, qm = q.copy(), q.copy()
            qp[j, k] += h
            qm[j, k] -= h
            fd[:, :, j, k] = (fill.evaluate(qp, v, a, False).tau - fill.evaluate(qm, v, a, False).tau) / (2 * h)
    # per effort (row i), relative to that effort's largest sensitivity (the swing's are ~1e-2 of the cylinders')
    scale = np.abs(fd).max(axis=(0, 2, 3))
    assert np.all(np.abs(fd - an).max(axis=(0, 2, 3)) < 1e-6 * scale), np.abs(fd - an).max(axis=(0, 2, 3)) / scale
    # the payload's path term is a real part of it (the paper's dig lacks it)
    assert np.abs(ev.dtau_dQ - ev0.dtau_dQ).max() > 1e3


def test_dig_to_lift_efforts_are_continuous_at_rest(model):
    """A dig ending at rest out of the soil: its last efforts equal the lift's at the same pose and payload."""
    sm, fill, paper = _dig_clients(model, ep.Terrain.flat())
    q = _dig_path(model, 9, z_end=0.3, x=(7.5, 5.0), z0=0.1)
    q[3:6] = _dig_path(model, 9, z_end=-0.9)[3:6]  # deep in the middle, out at the end
    zero = np.zeros_like(q)
    ev, ev0 = fill.evaluate(q, zero, zero, False), paper.evaluate(q, zero, zero, False)
    assert np.all(ev.extra["tip_force"][-1] == 0.0) and ev.extra["swept_volume"][-1] > 0.3
    payload = min(ev.extra["swept_volume"][-1], model.bucket.capacity) * sm.params.gamma  # as plan_cycle's lift
    assert ev.extra["payload"][-1] == pytest.approx(payload, rel=1e-12)
    lift = ExcavatorPhaseClient(model, "lift", payload=payload).evaluate(q[-1:], zero[:1], zero[:1], False)
    scale = np.abs(lift.tau).max()
    np.testing.assert_allclose(ev.tau[-1], lift.tau[0], rtol=0, atol=1e-9 * scale)
    assert np.abs(ev0.tau[-1] - lift.tau[0]).max() > 0.05 * scale  # the paper's dig jumps here


def test_planned_dig_to_lift_boundary(model):
    """The default cycle (min-time-direct): the dig's last dense sample and the lift's first, both at rest."""
    from excavator_pin.cycle import phase_client
    from excavator_pin.script import load_script

    script = load_script(model, None)
    res = ep.plan_cycle(model, script, mode="min-time-direct")
    dig, lift = res.phases[0], res.phases[1]
    assert res.success and dig.phase == "dig" and lift.phase == "lift"
    client = phase_client(model, "dig", script, dig.qa[0], dig.qa[-1])
    ev = client.evaluate(dig.qa, dig.qa_dot, dig.qa_ddot, False)
    # the dig's end payload is the lift's: soil density x swept volume (capped at the heaped capacity)
    payload = min(dig.swept_volume, model.bucket.capacity) * script.soil.gamma
    assert ev.extra["payload"][-1] == pytest.approx(payload, rel=1e-9)
    np.testing.assert_allclose(ev.tau, dig.tau_a, rtol=1e-9, atol=1e-6)  # the planner saw the same efforts
    # at rest on both sides (to round-off), so the efforts match to 1e-6 of the largest
    assert np.abs(dig.qa_dot[-1]).max() < 1e-9 and np.abs(lift.qa_dot[0]).max() < 1e-9
    np.testing.assert_allclose(dig.tau_a[-1], lift.tau_a[0], rtol=0, atol=1e-6 * np.abs(lift.tau_a[0]).max())


def test_outline_compiled_equals_numpy_bit_for_bit(model, rng):
    """The bucket outline's points and their derivatives (one compiled pass, kernels/clearance.py) are the
    numpy formulas' numbers exactly, on the dynamics' own bucket states and on random ones."""
    client = ExcavatorPhaseClient(model, "lift", payload=800.0, hydraulics="table1")
    M = 13
    qa = np.tile(model.qa_mid, (M, 1)) + rng.uniform(-0.4, 0.4, (M, 4)) * (model.qa_upper - model.qa_lower)
    traj = client._task({}, qa[:, 0]).dynamics(model, qa, rng.normal(size=(M, 4)) * 0.1, np.zeros((M, 4)))
    cases = [(traj.bucket_state, traj.dstate_dqa)]
    cases.append((rng.normal(size=(M, 6)) * [3, 3, 4, 1, 1, 1], rng.normal(size=(M, 6, 4))))
    cases.append((np.asfortranarray(cases[1][0]), cases[1][1][:, :, ::-1]))  # other strides
    for state, dstate in cases:
        for d in (dstate, None):
            got, want = client._outline(state, d), client._outline_numpy(state, d)
            np.testing.assert_array_equal(got[0], want[0])
            assert (got[1] is None) == (d is None)
            if d is not None:
                np.testing.assert_array_equal(got[1], want[1])
                assert np.array_equal(np.signbit(got[1]), np.signbit(want[1]))
