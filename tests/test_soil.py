"""Soil model: FEE against hand-computed values, swept volume against analytic areas, force."""

from __future__ import annotations

import math

import numpy as np
import pytest

import excavator_pin as ep
from excavator_pin.soil import (
    PRESETS,
    SoilError,
    SoilModel,
    SoilParameters,
    Terrain,
    fee_force,
    swept_volume,
)

R = math.radians


def fee_textbook(p: SoilParameters, d, w, alpha, rho, Vs):
    """The modified FEE exactly as printed (paper eq. 20-23), with cot and tan."""

    def cot(x):
        return 1.0 / math.tan(x)

    den = math.cos(rho + p.delta) + math.sin(rho + p.delta) * cot(p.beta + p.phi)
    Nw = (cot(p.beta) - math.tan(alpha)) * (math.cos(alpha) + math.sin(alpha) * cot(p.beta + p.phi)) / (2 * den)
    Nc = (1 + cot(p.beta) * cot(p.beta + p.phi)) / den
    Nq = (math.cos(alpha) + math.sin(alpha) * cot(p.beta + p.phi)) / den
    g = 9.81
    return d * d * w * p.gamma * g * Nw + p.c * w * d * Nc + Vs * p.gamma * g * Nq


def test_fee_hand_computed_value():
    # dry sand (c = 0), d = 0.4 m, w = 1.3 m, alpha = 10 deg, rho = 40 deg, Vs = 0.3 m3:
    # cot(26.5) = 2.00569, tan(10) = 0.17633, cot(63.5) = 0.49858,
    # cos a + sin a cot(b+f) = 1.07139, cos 65 + sin 65 cot 63.5 = 0.87449,
    # N_w = 1.82936 * 1.07139 / 1.74898 = 1.12063, N_q = 1.22516,
    # f = 0.16*1.3*1600*9.81*1.12063 + 0.3*1600*9.81*1.22516 = 3658.6 + 5769.0 = 9427.6 N
    p = PRESETS["dry_sand"]
    assert fee_force(p, 0.4, 1.3, R(10), R(40), 0.3) == pytest.approx(9427.6, rel=5e-4)


@pytest.mark.parametrize("name", list(PRESETS))
@pytest.mark.parametrize(
    "geom", [(0.5, 1.3, 0.0, R(30), 0.4), (0.3, 1.22, R(8), R(45), 0.0), (0.8, 1.3, R(-12), R(20), 1.1)]
)
def test_fee_matches_textbook_formula(name, geom):
    p = PRESETS[name]
    assert fee_force(p, *geom) == pytest.approx(fee_textbook(p, *geom), rel=1e-12)


def test_fee_derivatives_against_finite_differences():
    p = PRESETS["loam"]
    x = np.array([0.45, 1.3, R(6), R(35), 0.6])
    _, df = fee_force(p, *x, derivatives=True)
    h = 1e-7
    for j in range(5):
        e = np.zeros(5)
        e[j] = h
        fd = (fee_force(p, *(x + e)) - fee_force(p, *(x - e))) / (2 * h)
        assert df[j] == pytest.approx(fd, rel=1e-6)


def test_fee_is_finite_everywhere_in_range():
    rho = np.linspace(-math.pi, math.pi, 721)
    for p in PRESETS.values():
        f = fee_force(p, 0.5, 1.3, np.linspace(-0.6, 0.6, 721), rho, 1.0)
        assert np.all(np.isfinite(f)) and np.all(f >= 0)


def test_terrain_height_slope_distance():
    t = Terrain(np.array([[0.0, 0.0], [2.0, 1.0], [4.0, 1.0]]))
    z, s = t.height(np.array([-1.0, 1.0, 3.0, 5.0]))
    np.testing.assert_allclose(z, [0.0, 0.5, 1.0, 1.0])
    np.testing.assert_allclose(s, [0.0, 0.5, 0.0, 0.0])
    np.testing.assert_allclose(t.depth(np.array([[1.0, 0.0], [3.0, 2.0]])), [0.5, -1.0])
    # point above the sloped segment: distance along its normal
    sd = t.signed_distance(np.array([[1.0, 1.5], [3.0, 0.0], [-3.0, 0.5]]))
    np.testing.assert_allclose(sd, [1.0 / math.sqrt(1.25), -1.0, 0.5])
    with pytest.raises(SoilError, match="increasing"):
        Terrain(np.array([[0.0, 0.0], [0.0, 1.0]]))


def test_swept_volume_rectangle_and_arc():
    w = 1.3
    flat = Terrain.flat()
    down = np.column_stack([np.full(20, 6.0), np.linspace(0.2, -0.5, 20)])
    across = np.column_stack([np.linspace(6.0, 4.0, 50), np.full(50, -0.5)])
    up = np.column_stack([np.full(20, 4.0), np.linspace(-0.5, 0.2, 20)])
    V = swept_volume(flat, w, np.concatenate([down, across[1:], up[1:]]))
    assert V[-1] == pytest.approx(w * 0.5 * 2.0, rel=1e-12)
    th = np.linspace(0.0, math.pi, 4001)
    arc = np.column_stack([5.0 + np.cos(th), -np.sin(th)])
    assert swept_volume(flat, w, arc)[-1] == pytest.approx(w * math.pi / 2, rel=1e-6)
    # a path above the ground sweeps nothing
    assert swept_volume(flat, w, arc * [1, -1] + [0, 0.1])[-1] == 0.0


def test_swept_volume_derivative(rng):
    t = Terrain(np.array([[0.0, 0.2], [5.0, -0.1], [9.0, 0.3]]))
    n = 12
    tip = np.column_stack([np.linspace(7.0, 4.0, n), -0.3 + 0.1 * rng.standard_normal(n)])
    _, dV = swept_volume(t, 1.3, tip, derivatives=True)
    h = 1e-7
    for j in range(n):
        for c in range(2):
            e = np.zeros_like(tip)
            e[j, c] = h
            fd = (swept_volume(t, 1.3, tip + e) - swept_volume(t, 1.3, tip - e)) / (2 * h)
            np.testing.assert_allclose(dV[:, j, c], fd, atol=1e-6)


def test_soil_force_direction_zero_outside_and_derivatives(model):
    sm = SoilModel.for_bucket(PRESETS["loam"], Terrain.flat(), model.bucket)
    S = np.array([[6.0, -0.4, -2.0, 0, 0, 0], [5.5, -0.01, -2.3, 0, 0, 0], [5.0, 0.2, -2.6, 0, 0, 0]])
    Vs = np.array([0.2, 0.4, 0.9])
    F, dF, dFv = sm.force(S, Vs)
    assert np.all(F[2] == 0.0)  # tip out of the soil
    assert 0 < np.linalg.norm(F[1]) < np.linalg.norm(F[0])  # engaging smoothly
    # independent route for the direction: the blade (tip -> lip) from Pinocchio's bucket frame
    import pinocchio as pin

    qa = ep.inverse_bucket_pose(model, [S[0, 0], S[0, 1], S[0, 2], 0.0])
    pin.framesForwardKinematics(model.pin_model, model.pin_data, ep.close_loops(model, qa))
    R = model.pin_data.oMf[model.bucket_frame].rotation
    o = model.bucket.outline
    u = R @ np.array([o[1, 0] - o[0, 0], 0.0, o[1, 1] - o[0, 1]])
    u = np.array([u[0], u[2]]) / np.linalg.norm([u[0], u[2]])
    n = np.array([-u[1], u[0]])  # blade normal on the side of the soil ahead (toward the machine)
    assert n[0] < 0
    f = F[0] / np.linalg.norm(F[0])
    # normal force against the blade face, friction up the blade: angle delta from -n
    assert math.acos(np.clip(f @ -n, -1, 1)) == pytest.approx(PRESETS["loam"].delta, abs=1e-9)
    assert f @ u > 0 and F[0, 0] > 0  # resists travel toward the machine
    h = 1e-7
    for j in range(6):
        e = np.zeros(6)
        e[j] = h
        fd = (sm.force(S + e, Vs)[0] - sm.force(S - e, Vs)[0]) / (2 * h)
        np.testing.assert_allclose(dF[:, :, j], fd, rtol=1e-5, atol=1e-3)
    fd = (sm.force(S, Vs + h)[0] - sm.force(S, Vs - h)[0]) / (2 * h)
    np.testing.assert_allclose(dFv, fd, rtol=1e-5, atol=1e-3)


def test_negative_swept_volume_never_pulls_the_bucket(model):
    p = PRESETS["dry_sand"]
    assert fee_force(p, 0.3, 1.3, 0.0, 0.5, -2.0) == fee_force(p, 0.3, 1.3, 0.0, 0.5, 0.0)
    _, df = fee_force(p, 0.3, 1.3, 0.0, 0.5, -2.0, derivatives=True)
    assert df[4] == 0.0
    sm = SoilModel.for_bucket(p, Terrain.flat(), model.bucket)
    # travel away from the machine inside the soil gives volume back, never a pulling force
    path = np.column_stack([np.linspace(5.0, 7.0, 30), np.full(30, -0.3), np.full(30, -2.0), np.zeros((30, 3))])
    F, Vs = sm.path_force(path)
    assert Vs[-1] < 0 and np.all(F[:, 0] > 0)


def test_soil_force_drives_dig_task(model):
    """The soil model plugs into the dig task dynamics through its ForceFunction."""
    qa = np.array([ep.inverse_bucket_pose(model, [6.0, -0.5, -2.2, 0.0])])
    sm = SoilModel.for_bucket(PRESETS["clay"], Terrain.flat(), model.bucket)
    task = ep.digging(sm.force_function(np.array([0.5])))
    r = task.dynamics(model, qa, np.zeros((1, 4)), np.zeros((1, 4)), derivatives=True)
    r0 = ep.returning().dynamics(model, qa, np.zeros((1, 4)), np.zeros((1, 4)))
    assert np.linalg.norm(r.tip_force) > 1e4
    assert np.abs(r.tau_a - r0.tau_a).max() > 1e4
