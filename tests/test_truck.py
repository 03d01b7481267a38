"""The truck obstacle: values where they are known, derivatives against finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

import excavator_pin as ep
from excavator_pin.truck import Truck, truck_clearance


def test_clearance_over_and_away_from_the_box():
    t = Truck()
    H = t.box_height + t.clearance
    # over the box centre (swing towards the truck, radius = distance)
    c, _, dz, _ = truck_clearance(t, np.array([t.distance]), np.array([3.5]), np.array([t.swing]))
    assert c[0] == pytest.approx(3.5 - H) and dz[0] == pytest.approx(1.0)
    # over a corner of the box, still the full requirement
    r = math.hypot(t.distance + 0.5 * t.box_width, 0.5 * t.box_length)
    th = t.swing + math.atan2(0.5 * t.box_length, t.distance + 0.5 * t.box_width)
    c, *_ = truck_clearance(t, np.array([r]), np.array([1.0]), np.array([th]))
    assert c[0] == pytest.approx(1.0 - H, abs=1e-9)
    # beyond the band (in front of the machine, or just outside the box's end): never active
    c, *_ = truck_clearance(t, np.array([6.0, t.distance + 0.5 * t.box_width + t.band + 0.01]), np.zeros(2), 0.0)
    assert c[0] == pytest.approx(1.0)
    c, *_ = truck_clearance(t, np.array([t.distance + 0.5 * t.box_width + t.band + 0.01]), np.zeros(1), t.swing)
    assert c[0] == pytest.approx(1.0)


def test_derivatives_against_finite_differences():
    rng = np.random.default_rng(20261215)
    t = Truck()
    n = 400
    # points around the box and its band, where the requirement changes
    r = rng.uniform(3.5, 8.5, n)
    th = t.swing + rng.uniform(-0.7, 0.7, n)
    z = rng.uniform(0.0, 4.0, n)
    _, dr, dz, dth = truck_clearance(t, r, z, th)
    h = 1e-6
    for arg, d in ((0, dr), (1, dz), (2, dth)):
        xp, xm = [r.copy(), z.copy(), th.copy()], [r.copy(), z.copy(), th.copy()]
        xp[arg] += h
        xm[arg] -= h
        fd = (truck_clearance(t, *xp)[0] - truck_clearance(t, *xm)[0]) / (2 * h)
        np.testing.assert_allclose(d, fd, atol=1e-6 * max(1.0, np.abs(fd).max()))
    band = (dr != 0) | (dth != 0)
    assert band.sum() > 20  # the sample really crossed the smooth band


def test_bad_trucks_are_refused():
    with pytest.raises(ep.ExcavatorPinError, match="box_height"):
        Truck(box_height=-1.0)
    with pytest.raises(ep.ExcavatorPinError, match="unknown keys"):
        Truck.from_dict({"height": 3.0})
    with pytest.raises(ep.ExcavatorPinError, match="number"):
        Truck.from_dict({"distance": "far"})
    with pytest.raises(ep.ExcavatorPinError, match="numbers"):
        Truck.from_dict({"clearance": True})
    with pytest.raises(ep.ExcavatorPinError, match="swing axis"):
        Truck(distance=1.0)
    assert Truck(distance=np.int64(7), box_height=np.float32(3.0)).distance == 7.0  # numpy numbers are fine
