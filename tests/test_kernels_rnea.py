"""The compiled value-only RNEA of the tree (excavator_pin.kernels.rnea) against Pinocchio.

Checked against ``pinocchio.rnea`` on the shipped 30 t and 20 t models and on a small model with every
supported joint type; with a payload that varies per sample against the Pinocchio loop of
``dynamics.engine._tree``; through ``inverse_dynamics_trajectory`` against the same call on the Pinocchio
loop; statically against Pinocchio's gravity torque and against the gradient of the potential energy
(finite differences); the fallback to Pinocchio for a joint type the kernel does not run.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import excavator_pin as ep
from excavator_pin.dynamics.engine import _engine, _tree
from excavator_pin.kernels import rnea as kr
from excavator_pin.model import load_model, shipped_model_path

#: relative agreement asked of every sample (relative to its largest effort)
RTOL = 1e-10


@pytest.fixture(scope="module", params=["excavator_30t", "excavator_20t"])
def shipped(request) -> ep.ExcavatorModel:
    return load_model(shipped_model_path(request.param))


def _states(rng, N, nv, scale=1.0):
    return tuple(np.ascontiguousarray(scale * rng.normal(size=(N, nv))) for _ in range(3))


def _assert_close(got, want, rtol=RTOL):
    """Each sample's efforts to ``rtol`` of its largest one."""
    scale = np.max(np.abs(want), axis=1, keepdims=True)
    assert np.all(scale > 0)
    err = np.max(np.abs(got - want) / scale)
    assert err < rtol, err


def _kernel_tau(pm, Q, V, A, mass=None, payload=(-1, None, None)):
    packed = kr.pack_tree(pm, *payload)
    assert packed is not None
    TR = np.full(Q.shape, np.nan)
    mass = np.zeros(Q.shape[0]) if mass is None else mass
    kr.get()(Q, V, A, mass, *packed, TR)
    return TR


def _pin_tau(pm, Q, V, A):
    data = pm.createData()
    return np.array([pin.rnea(pm, data, q, v, a) for q, v, a in zip(Q, V, A)])


def test_kernel_matches_pinocchio_on_the_shipped_models(shipped):
    """Random configurations, rates and accelerations (some large): the kernel gives pin.rnea's efforts."""
    pm = shipped.pin_model
    rng = np.random.default_rng(7)
    for scale in (0.1, 1.0, 10.0):
        Q, V, A = _states(rng, 50, pm.nv, scale)
        _assert_close(_kernel_tau(pm, Q, V, A), _pin_tau(pm, Q, V, A))
    joints = {pm.joints[j].shortname() for j in range(1, pm.njoints)}
    assert {"JointModelRZ", "JointModelRevoluteUnaligned", "JointModelPX"} <= joints
    assert list(pm.parents) != list(range(-1, pm.njoints - 1))  # a tree, not a chain


def _every_joint_model(rng) -> pin.Model:
    """A branching tree of every supported joint type, random placements, inertias, armature, gravity."""
    pm = pin.Model()
    kinds = [
        pin.JointModelRX(),
        pin.JointModelRY(),
        pin.JointModelRZ(),
        pin.JointModelRevoluteUnaligned(*(rng.normal(size=3) / np.sqrt(3))),
        pin.JointModelPX(),
        pin.JointModelPY(),
        pin.JointModelPZ(),
        pin.JointModelPrismaticUnaligned(*(rng.normal(size=3) / np.sqrt(3))),
    ]
    for i, jm in enumerate(kinds):
        if hasattr(jm, "axis"):  # the unaligned ones: a unit axis, as Pinocchio expects
            jm.axis = jm.axis / np.linalg.norm(jm.axis)
        parent = 0 if i == 0 else int(rng.integers(0, i + 1))  # any earlier joint: branches
        placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))
        j = pm.addJoint(parent, jm, placement, f"j{i}")
        c = rng.normal(size=3) * 0.3
        L = rng.normal(size=(3, 3))
        pm.appendBodyToJoint(j, pin.Inertia(rng.uniform(0.5, 5.0), c, L @ L.T + 0.1 * np.eye(3)), pin.SE3.Identity())
    pm.armature = rng.uniform(0.0, 0.5, size=pm.nv)
    pm.gravity = pin.Motion(np.concatenate([rng.normal(size=3) * 5.0, np.zeros(3)]))
    return pm


def test_kernel_matches_pinocchio_for_every_supported_joint_type():
    rng = np.random.default_rng(11)
    for _ in range(3):
        pm = _every_joint_model(rng)
        Q, V, A = _states(rng, 40, pm.nv)
        _assert_close(_kernel_tau(pm, Q, V, A), _pin_tau(pm, Q, V, A))


def test_per_sample_payload_parameters_match_pinocchio():
    """The payload body's parameters base + m_k unit per sample give pin.rnea with that body's inertia."""
    rng = np.random.default_rng(13)
    pm = _every_joint_model(rng)
    body = 5
    base = pm.inertias[body].toDynamicParameters()
    unit = pin.Inertia(1.0, rng.normal(size=3) * 0.2, np.diag(rng.uniform(0.01, 0.1, size=3))).toDynamicParameters()
    Q, V, A = _states(rng, 30, pm.nv)
    mass = rng.uniform(0.0, 20.0, size=30)
    got = _kernel_tau(pm, Q, V, A, mass, (body, base, unit))
    want = np.empty_like(got)
    data = pm.createData()
    for k in range(30):
        pm.inertias[body] = pin.Inertia.FromDynamicParameters(base + mass[k] * unit)
        want[k] = pin.rnea(pm, data, Q[k], V[k], A[k])
    _assert_close(got, want)


def test_tree_with_a_varying_payload_matches_the_pinocchio_loop(shipped):
    """engine._tree, values: the compiled route gives the Pinocchio loop's efforts for a filling bucket,
    a constant payload and an uneven one, and leaves the model with the last sample's payload."""
    eng = _engine(shipped)
    rng = np.random.default_rng(17)
    N, nv = 41, eng.nv
    Q, V, A = _states(rng, N, nv)
    for mass in (np.linspace(0.0, 2500.0, N), np.full(N, 900.0), rng.choice([0.0, 300.0, 1800.0], size=N)):
        got, want = np.full((N, nv), np.nan), np.full((N, nv), np.nan)
        _tree(eng, Q, V, A, mass, False, got)
        assert eng.current_payload == mass[-1]
        _tree(eng, Q, V, A, mass, False, want, compiled=False)
        _assert_close(got, want)
        assert np.max(np.abs(got[:, 0])) > 0
    assert eng.rnea() is not None  # the compiled route ran


def test_tree_any_input_layout(model):
    """Strided rates and accelerations and a strided output go through (copied), as Pinocchio's loop."""
    eng = _engine(model)
    rng = np.random.default_rng(19)
    N, nv = 9, eng.nv
    Q = rng.normal(size=(N, nv))
    V, A = rng.normal(size=(nv, N)).T, rng.normal(size=(N, 2 * nv))[:, ::2]
    mass = np.linspace(0.0, 500.0, N)
    out = np.full((N, 2 * nv), np.nan)[:, ::2]
    want = np.empty((N, nv))
    _tree(eng, Q, V, A, mass, False, out)
    _tree(eng, Q, V, A, mass, False, want, compiled=False)
    _assert_close(out, want)


def test_public_trajectory_equals_the_pinocchio_loop(model, monkeypatch):
    """inverse_dynamics_trajectory (values) with the compiled RNEA gives what it gives on Pinocchio's loop,
    and what the derivative route (computeRNEADerivatives) gives, to round-off."""
    rng = np.random.default_rng(29)
    eng = _engine(model)
    N = 31
    qa = np.linspace(model.qa_lower, model.qa_upper, N + 2)[1:-1]
    dqa, ddqa = rng.normal(size=(N, 4)) * 0.2, rng.normal(size=(N, 4)) * 0.5
    payload = np.linspace(0.0, 2000.0, N)
    force = rng.normal(size=(N, 2)) * 1e4
    kw = {"payload": payload, "tip_force": force}
    got = ep.inverse_dynamics_trajectory(model, qa, dqa, ddqa, **kw)
    assert eng.rnea() is not None
    with monkeypatch.context() as m:
        m.setattr(eng, "_rnea", False)  # "unsupported": the Pinocchio loop
        ref = ep.inverse_dynamics_trajectory(model, qa, dqa, ddqa, **kw)
    full = ep.inverse_dynamics_trajectory(model, qa, dqa, ddqa, derivatives=True, **kw)
    for name in ("tau_tree", "tau_a"):
        _assert_close(getattr(got, name), getattr(ref, name))
        _assert_close(getattr(got, name), getattr(full, name))
    np.testing.assert_array_equal(got.q, ref.q)


def test_static_efforts_are_the_gravity_torque(shipped):
    """v = a = 0: the efforts are Pinocchio's generalised gravity and the gradient of the potential energy
    (central differences), with the payload in the bucket."""
    eng = _engine(shipped)
    rng = np.random.default_rng(31)
    N, nv = 12, eng.nv
    Q = rng.uniform(-1.0, 1.0, size=(N, nv))
    Z = np.zeros((N, nv))
    mass = np.full(N, 1200.0)
    TR = np.empty((N, nv))
    _tree(eng, Q, Z, Z, mass, False, TR)
    eng.set_payload(1200.0)
    dm, dd = eng.dyn_model, eng.dyn_data
    grav = np.array([pin.computeGeneralizedGravity(dm, dd, q).copy() for q in Q])
    _assert_close(TR, grav)
    h = 1e-6
    for k in range(3):
        grad = np.empty(nv)
        for i in range(nv):
            e = np.zeros(nv)
            e[i] = h
            up = pin.computePotentialEnergy(dm, dd, Q[k] + e)
            down = pin.computePotentialEnergy(dm, dd, Q[k] - e)
            grad[i] = (up - down) / (2 * h)
        # Pinocchio's potential energy is -m g.c: its gradient is the gravity torque
        np.testing.assert_allclose(TR[k], grad, rtol=0, atol=1e-6 * np.max(np.abs(TR[k])))


def test_unsupported_joint_types_are_refused():
    rng = np.random.default_rng(37)
    pm = _every_joint_model(rng)
    assert kr.pack_tree(pm) is not None
    for jm in (pin.JointModelSpherical(), pin.JointModelRUBZ(), pin.JointModelFreeFlyer()):
        other = pin.Model(pm)
        j = other.addJoint(2, jm, pin.SE3.Identity(), "other")
        other.appendBodyToJoint(j, pin.Inertia.Random(), pin.SE3.Identity())
        assert kr.pack_tree(other) is None


def test_tree_falls_back_to_pinocchio_when_unsupported(model, monkeypatch):
    """A tree the kernel does not run (packing says so): _tree gives the Pinocchio loop's numbers exactly."""
    eng = _engine(model)
    monkeypatch.setattr(eng, "_rnea", None)  # repacked on next use, restored afterwards
    monkeypatch.setattr(kr, "pack_tree", lambda *args, **kw: None)
    rng = np.random.default_rng(41)
    N, nv = 7, eng.nv
    Q, V, A = _states(rng, N, nv)
    mass = np.linspace(0.0, 900.0, N)
    got, want = np.empty((N, nv)), np.empty((N, nv))
    _tree(eng, Q, V, A, mass, False, got)
    assert eng._rnea is False and eng.rnea() is None
    _tree(eng, Q, V, A, mass, False, want, compiled=False)
    np.testing.assert_array_equal(got, want)


def test_kernel_one_signature_and_keyed_cache(model):
    """Exactly one compiled signature: another type raises instead of compiling; the cache keyed to all
    kernel files."""
    from excavator_pin.kernels import jit

    k = kr.get()
    packed = kr.pack_tree(model.pin_model)
    Q = np.zeros((2, model.nv), np.float32)
    with pytest.raises(TypeError):
        k(Q, Q, Q, np.zeros(2), *packed, np.zeros((2, model.nv)))
    assert len(k.signatures) == 1 and jit.keyed_to_all_sources(k)
