"""Projected inverse dynamics checked by independent routes.

* Pinocchio's own constrained forward dynamics (``pin.constraintDynamics``);
* energy balance along a trajectory (``computeKineticEnergy`` / ``computePotentialEnergy``);
* statics against the gradient of the potential energy through ``close_loops``;
* virtual work of the tip force against finite differences of the tip position;
* every analytic derivative against central finite differences.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_qa

import excavator_pin as ep
from excavator_pin import hydraulics
from excavator_pin.dynamics import DynamicsResult, DynamicsTrajectory, inverse_dynamics, inverse_dynamics_trajectory


def _inner_qa(model, rng, n, margin=0.02):
    qa = random_qa(model, rng, n)
    return np.clip(qa, model.qa_lower + margin, model.qa_upper - margin)


def _payload_model(model, mass):
    """An independent tree with the soil added to the bucket inertia."""
    pm = pin.Model(model.pin_model)
    j = pm.frames[model.bucket_frame].parentJoint
    b = model.bucket
    soil = pin.Inertia(mass, np.array(b.soil_centroid), mass * np.diag(b.soil_gyration))
    pm.inertias[j] = pm.inertias[j] + soil
    return pm


def _plane_to_world(model, q, f_u):
    d = model.pin_model.createData()
    pin.framesForwardKinematics(model.pin_model, d, q)
    R = d.oMf[model.plane_frame].rotation
    return R @ np.array([f_u[0], 0.0, f_u[1]])


@pytest.mark.parametrize("case", ["plain", "payload", "tip_force", "both"])
def test_constrained_forward_dynamics_round_trip(model, rng, case):
    mass = 1800.0 if case in ("payload", "both") else 0.0
    f_u = np.array([-6.0e4, 4.0e4]) if case in ("tip_force", "both") else np.zeros(2)
    pm = _payload_model(model, mass)
    data = pm.createData()
    cms = model.loop_constraint_models()
    cds = pin.StdVec_RigidConstraintData()
    for cm in cms:
        cds.append(cm.createData())
    pin.initConstraintDynamics(pm, data, cms, cds)
    prox = pin.ProximalSettings(1e-12, 1e-9, 50)
    for qa in _inner_qa(model, rng, 6):
        dqa = rng.normal(size=4) * [0.4, 0.15, 0.15, 0.15]
        ddqa = rng.normal(size=4) * [0.3, 0.3, 0.3, 0.3]
        r = inverse_dynamics(model, qa, dqa, ddqa, payload=mass, tip_force=f_u)
        tau = np.zeros(model.nv)
        tau[model.idx_a] = r.tau_a
        # the tip force as Pinocchio external force on the bucket joint
        fext = pin.StdVec_Force()
        for _ in range(pm.njoints):
            fext.append(pin.Force.Zero())
        d2 = pm.createData()
        pin.framesForwardKinematics(pm, d2, r.q)
        jb = pm.frames[model.tip_frame].parentJoint
        f_w = _plane_to_world(model, r.q, f_u)
        oMi = d2.oMi[jb]
        p_tip = d2.oMf[model.tip_frame].translation
        f_local = oMi.rotation.T @ f_w
        arm = oMi.rotation.T @ (p_tip - oMi.translation)
        fext[jb] = pin.Force(f_local, np.cross(arm, f_local))
        ddq = pin.constraintDynamics(pm, data, r.q, r.v, tau, cms, cds, prox) if case in ("plain", "payload") else None
        if ddq is None:
            # add J^T f as generalised force (Pinocchio's constraintDynamics has no fext argument)
            J = pin.computeFrameJacobian(pm, d2, r.q, model.tip_frame, pin.LOCAL_WORLD_ALIGNED)[:3]
            ddq = pin.constraintDynamics(pm, data, r.q, r.v, tau + J.T @ f_w, cms, cds, prox)
            # cross-check the generalised force against rnea with fext
            tau_fext = pin.rnea(pm, pm.createData(), r.q, r.v, r.a, fext)
            np.testing.assert_allclose(tau_fext, pin.rnea(pm, pm.createData(), r.q, r.v, r.a) - J.T @ f_w, atol=1e-6)
        err = np.abs(ddq[model.idx_a] - ddqa)
        assert np.max(err) / max(np.max(np.abs(ddqa)), 1e-3) < 1e-6
        np.testing.assert_allclose(ddq, r.a, atol=1e-6)
        # pin loads: Pinocchio's contact forces are the world-axes version of lambda
        for i in range(len(model.loops)):
            lam_w = _plane_to_world(model, r.q, r.lam[2 * i : 2 * i + 2])
            np.testing.assert_allclose(cds[i].contact_force.linear, lam_w, atol=1e-5 * max(1.0, np.abs(r.lam).max()))


def _smooth_trajectory(model, n, T):
    t = np.linspace(0.0, T, n)
    q0 = model.qa_lower + 0.15 * (model.qa_upper - model.qa_lower)
    q0[0] = -0.3
    amp = 0.7 * (model.qa_upper - model.qa_lower)
    amp[0] = 1.2
    s = 0.5 * (1 - np.cos(np.pi * t / T))
    ds = 0.5 * np.pi / T * np.sin(np.pi * t / T)
    dds = 0.5 * (np.pi / T) ** 2 * np.cos(np.pi * t / T)
    return t, q0 + np.outer(s, amp), np.outer(ds, amp), np.outer(dds, amp)


@pytest.mark.parametrize("mass", [0.0, 2000.0])
def test_energy_balance(model, mass):
    from scipy.integrate import simpson

    t, qa, dqa, ddqa = _smooth_trajectory(model, 1201, 3.0)
    traj = inverse_dynamics_trajectory(model, qa, dqa, ddqa, payload=mass)
    work = simpson(np.sum(traj.tau_a * dqa, axis=1), x=t)
    pm = _payload_model(model, mass)
    d = pm.createData()

    def energy(k):
        return pin.computeKineticEnergy(pm, d, traj.q[k], traj.v[k]) + pin.computePotentialEnergy(pm, d, traj.q[k])

    dE = energy(-1) - energy(0)
    scale = simpson(np.abs(np.sum(traj.tau_a * dqa, axis=1)), x=t)
    assert abs(dE) > 1e4  # the motion lifts the front: a meaningful change
    assert abs(work - dE) / scale < 1e-5


def test_statics_is_gradient_of_potential_energy(model, rng):
    d = model.pin_model.createData()
    h = 1e-6
    for qa in _inner_qa(model, rng, 5):
        r = inverse_dynamics(model, qa, np.zeros(4), np.zeros(4))
        grad = np.empty(4)
        for j in range(4):
            e = np.zeros(4)
            e[j] = h
            Vp = pin.computePotentialEnergy(model.pin_model, d, ep.close_loops(model, qa + e))
            Vm = pin.computePotentialEnergy(model.pin_model, d, ep.close_loops(model, qa - e))
            grad[j] = (Vp - Vm) / (2 * h)
        np.testing.assert_allclose(r.tau_a, grad, rtol=1e-6, atol=1e-6 * np.abs(grad).max())
        assert abs(r.tau_a[0]) < 1e-6  # gravity does not load the swing


def test_tip_force_virtual_work(model, rng):
    h = 1e-6
    for qa in _inner_qa(model, rng, 5):
        dqa, ddqa = rng.normal(size=4) * 0.1, rng.normal(size=4) * 0.1
        f = rng.normal(size=2) * 5e4
        r0 = inverse_dynamics(model, qa, dqa, ddqa)
        r1 = inverse_dynamics(model, qa, dqa, ddqa, tip_force=f)
        Jtip = np.empty((2, 4))
        for j in range(4):
            e = np.zeros(4)
            e[j] = h
            pp = ep.bucket_pose(model, qa + e)
            pm_ = ep.bucket_pose(model, qa - e)
            Jtip[:, j] = (np.array([pp.x, pp.z]) - np.array([pm_.x, pm_.z])) / (2 * h)
        # the actuators must balance the soil: tau_a(f) - tau_a(0) = -(d tip / d qa)^T f
        np.testing.assert_allclose(r1.tau_a - r0.tau_a, -Jtip.T @ f, rtol=1e-6, atol=1e-6 * np.abs(f).max())


def _fd_derivatives(model, qa, dqa, ddqa, mass, f, h=1e-6):
    def tau(x, y, z, m=mass, ff=f):
        return inverse_dynamics(model, x, y, z, payload=m, tip_force=ff).tau_a

    out = []
    for which in range(3):
        D = np.empty((4, 4))
        for j in range(4):
            args_p = [qa.copy(), dqa.copy(), ddqa.copy()]
            args_m = [qa.copy(), dqa.copy(), ddqa.copy()]
            args_p[which][j] += h
            args_m[which][j] -= h
            D[:, j] = (tau(*args_p) - tau(*args_m)) / (2 * h)
        out.append(D)
    dm = tau(qa, dqa, ddqa, mass + 1.0) - tau(qa, dqa, ddqa, mass)  # tau is affine in the mass
    df = np.stack([(tau(qa, dqa, ddqa, mass, f + e) - tau(qa, dqa, ddqa, mass, f - e)) / 2.0 for e in np.eye(2)], 1)
    return (*out, dm, df)


def _rel(A, B):
    return np.max(np.abs(A - B)) / max(np.max(np.abs(B)), 1e-12)


@pytest.mark.parametrize("case", ["plain", "loaded"])
def test_analytic_derivatives_against_finite_differences(model, rng, case):
    for qa in _inner_qa(model, rng, 4):
        dqa = rng.normal(size=4) * [0.5, 0.2, 0.2, 0.2]
        ddqa = rng.normal(size=4) * [0.3, 0.4, 0.4, 0.4]
        mass = 2000.0 if case == "loaded" else 0.0
        f = rng.normal(size=2) * 8e4 if case == "loaded" else np.zeros(2)
        r = inverse_dynamics(model, qa, dqa, ddqa, payload=mass, tip_force=f, derivatives=True)
        fq, fv, fa, fm, ff = _fd_derivatives(model, qa, dqa, ddqa, mass, f)
        assert _rel(r.dtau_dqa, fq) < 1e-6
        assert _rel(r.dtau_dqa_dot, fv) < 1e-6
        assert _rel(r.dtau_dqa_ddot, fa) < 1e-6
        assert _rel(r.dtau_dpayload, fm) < 1e-6
        assert _rel(r.dtau_dforce, ff) < 1e-6
        # and the mass matrix in actuated coordinates is symmetric positive definite
        np.testing.assert_allclose(r.dtau_dqa_ddot, r.dtau_dqa_ddot.T, atol=1e-9 * np.abs(r.dtau_dqa_ddot).max())
        assert np.all(np.linalg.eigvalsh(r.dtau_dqa_ddot) > 0)


def test_trajectory_matches_single_samples(model, rng):
    qa = _inner_qa(model, rng, 5)
    dqa, ddqa = rng.normal(size=(5, 4)) * 0.1, rng.normal(size=(5, 4)) * 0.1
    traj = inverse_dynamics_trajectory(model, qa, dqa, ddqa, payload=np.linspace(0, 2000, 5), derivatives=True)
    for k in range(5):
        r = inverse_dynamics(model, qa[k], dqa[k], ddqa[k], payload=traj.payload[k], derivatives=True)
        np.testing.assert_allclose(traj.tau_a[k], r.tau_a, rtol=1e-10, atol=1e-6)
        np.testing.assert_allclose(traj.dtau_dqa[k], r.dtau_dqa, rtol=1e-9, atol=1e-5)


def test_hydraulic_view(model, rng):
    qa = _inner_qa(model, rng, 1)[0]
    r = inverse_dynamics(model, qa, [0.2, 0.05, -0.04, 0.0], np.zeros(4), payload=1000.0)
    heads = np.array([c.head_area for c in model.cylinders])
    rods = np.array([c.rod_area for c in model.cylinders])
    F = r.tau_a[1:]
    np.testing.assert_allclose(r.p_head * heads - r.p_rod * rods, F)
    assert np.all((r.p_head == 0) | (r.p_rod == 0))
    np.testing.assert_allclose(r.flow[1:], [heads[0] * 0.05, rods[1] * 0.04, 0.0])
    assert r.flow[0] == pytest.approx(model.swing.volume_per_radian * 0.2)
    assert r.power_total == pytest.approx(np.sum(np.maximum(r.tau_a * r.dqa, 0)))
    # swing motor figures: 93.1 kN m at about the swing relief (27.9 MPa, with ~8 % losses)
    assert hydraulics.swing_pressure(model, 93.1e3) == pytest.approx(25.7e6, rel=0.01)
    np.testing.assert_allclose(hydraulics.actuator_capacity(model)[1:] / 1e3, [1056, 606, 491], rtol=2e-3)


def test_save_load_round_trip(model, rng, tmp_path):
    qa = _inner_qa(model, rng, 3)
    traj = inverse_dynamics_trajectory(model, qa, np.zeros((3, 4)), np.zeros((3, 4)), derivatives=True)
    traj.save(tmp_path / "t.npz")
    back = DynamicsTrajectory.load(tmp_path / "t.npz")
    np.testing.assert_array_equal(back.tau_a, traj.tau_a)
    np.testing.assert_array_equal(back.dtau_dqa, traj.dtau_dqa)
    r = traj.sample(1)
    r.save(tmp_path / "r.json")
    r2 = DynamicsResult.load(tmp_path / "r.json")
    np.testing.assert_allclose(r2.tau_a, r.tau_a)


def test_deprecated_derivative_names(model, rng, tmp_path):
    """The old names (dtau_ddqa meant qa_dot) still read, with a warning; old files still load."""
    qa = _inner_qa(model, rng, 2)
    traj = inverse_dynamics_trajectory(model, qa, 0.1 * np.ones((2, 4)), np.zeros((2, 4)), derivatives=True)
    one = inverse_dynamics(model, qa[0], 0.1 * np.ones(4), np.zeros(4), derivatives=True)
    old_names = {"dtau_dqa_dot": "dtau_ddqa", "dtau_dqa_ddot": "dtau_dddqa", "dstate_dqa_dot": "dstate_ddqa"}
    for r in (traj, one, traj.sample(0)):
        for new, old in old_names.items():
            with pytest.warns(DeprecationWarning, match=f"{old} is deprecated.*use {new}"):
                assert getattr(r, old) is getattr(r, new)
    arrays = {old_names.get(f.name, f.name): getattr(traj, f.name) for f in fields(traj)}
    np.savez(tmp_path / "old.npz", **arrays)
    back = DynamicsTrajectory.load(tmp_path / "old.npz")
    np.testing.assert_array_equal(back.dtau_dqa_ddot, traj.dtau_dqa_ddot)
    np.testing.assert_array_equal(back.dstate_dqa_dot, traj.dstate_dqa_dot)


def test_bad_inputs(model):
    with pytest.raises(ep.ExcavatorPinError, match="shape"):
        inverse_dynamics(model, model.qa_mid, np.zeros(3), np.zeros(4))
    with pytest.raises(ep.ExcavatorPinError, match="payload"):
        inverse_dynamics(model, model.qa_mid, np.zeros(4), np.zeros(4), payload=-1.0)
    with pytest.raises(ep.ExcavatorPinError, match="tip_force"):
        inverse_dynamics(model, model.qa_mid, np.zeros(4), np.zeros(4), tip_force=[np.nan, 0.0])
    with pytest.raises(ep.LoopClosureError):
        inverse_dynamics(model, model.qa_upper + 0.1, np.zeros(4), np.zeros(4))
    with pytest.raises(ep.ExcavatorPinError, match=r"qa must have shape \(4,\) for one sample, got \(1, 4\)"):
        inverse_dynamics(model, model.qa_mid[None], np.zeros(4), np.zeros(4))
    with pytest.raises(ep.ExcavatorPinError, match=r"dqa\[0, 2\] is nan"):
        inverse_dynamics(model, model.qa_mid, [0.0, 0.0, np.nan, 0.0], np.zeros(4))
    qa = np.tile(model.qa_mid, (3, 1))
    with pytest.raises(ep.ExcavatorPinError, match=r"payload must be a scalar or have shape \(3,\)"):
        inverse_dynamics_trajectory(model, qa, 0 * qa, 0 * qa, payload=np.ones(2))
    with pytest.raises(ep.LoopClosureError, match="sample 1"):
        inverse_dynamics_trajectory(model, np.vstack([qa[0], model.qa_upper + 0.1, qa[0]]), 0 * qa, 0 * qa)


def test_newton_polish_path(model, rng, monkeypatch):
    """Samples whose closed-form configuration misses the loops are polished by close_loops, exactly."""
    import excavator_pin.dynamics as dyn

    qa = _inner_qa(model, rng, 6)
    dqa, ddqa = rng.normal(size=(6, 4)) * 0.1, rng.normal(size=(6, 4)) * 0.1
    ref = inverse_dynamics_trajectory(model, qa, dqa, ddqa, payload=800.0, derivatives=True)
    exact = dyn.planar_configuration

    def perturbed(m, QA):
        Q = exact(m, QA).copy()
        Q[::2, m.idx_p] += 1e-5  # every other sample misses its loops by about 1e-5 m
        return Q

    monkeypatch.setattr(dyn, "planar_configuration", perturbed)
    got = inverse_dynamics_trajectory(model, qa, dqa, ddqa, payload=800.0, derivatives=True)
    np.testing.assert_allclose(got.q, ref.q, atol=1e-12)
    np.testing.assert_allclose(got.tau_a, ref.tau_a, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(got.dtau_dqa, ref.dtau_dqa, rtol=1e-8, atol=1e-4)


def test_tree_loop_equals_one_pinocchio_call_per_sample_bit_for_bit(model):
    """engine._tree (rows by iteration, the payloads' parameters summed at once, Pinocchio's tau array
    reused) gives what a plain loop of set_payload + computeRNEADerivatives / rnea per sample gives, bit for
    bit: a varying payload (a filling bucket), a constant one, with and without derivatives (the Pinocchio
    loop: values go by the compiled RNEA unless compiled=False, tested in test_kernels_rnea.py)."""
    import pinocchio as pin

    from excavator_pin.dynamics.engine import _engine, _tree

    eng = _engine(model)
    eng.kernels()
    rng = np.random.default_rng(23)
    N, nv = 9, eng.nv
    Q, V, A = (rng.normal(size=(N, nv)) for _ in range(3))
    for mass in (np.linspace(0.0, 1800.0, N), np.full(N, 700.0), np.array([0, 0, 500, 500, 0, 900, 900, 900, 1.5])):
        for deriv in (True, False):
            TR, DTQ, DTV, MM, UNIT = (np.empty((N, nv)), *(np.empty((N, nv, nv)) for _ in range(3)), np.empty((N, nv)))
            _tree(eng, Q, V, A, mass, deriv, TR, DTQ, DTV, MM, UNIT if deriv else None, compiled=False)
            ref = np.empty((N, nv)), np.empty((N, nv, nv)), np.empty((N, nv, nv)), np.empty((N, nv, nv))
            for k in range(N):
                eng.set_payload(float(mass[k]))
                if deriv:
                    ref[1][k], ref[2][k], ref[3][k] = pin.computeRNEADerivatives(
                        eng.dyn_model, eng.dyn_data, Q[k], V[k], A[k]
                    )
                    ref[0][k] = eng.dyn_data.tau
                    np.testing.assert_array_equal(UNIT[k], pin.rnea(eng.unit_model, eng.unit_data, Q[k], V[k], A[k]))
                else:
                    ref[0][k] = pin.rnea(eng.dyn_model, eng.dyn_data, Q[k], V[k], A[k])
            np.testing.assert_array_equal(TR, ref[0])
            if deriv:
                for got, want in zip((DTQ, DTV, MM), ref[1:]):
                    np.testing.assert_array_equal(got, want)
    assert eng.current_payload == 1.5
