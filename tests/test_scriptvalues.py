"""A script's poses and constraint overrides: degrees caught, poses reached, unit hints for overrides."""

from __future__ import annotations

import math

import numpy as np
import pytest

import excavator_pin as ep
from excavator_pin import script
from excavator_pin.constraints import Limits
from excavator_pin.scriptvalues import ScriptError, check_overrides, script_pose, script_radians


def test_angles_in_degrees_are_refused_and_beyond_pi_wrapped_with_a_warning():
    w: list[str] = []
    assert script_radians(1.2, "s", "angle", w, "x") == 1.2 and not w
    assert script_radians(math.pi + 5e-4, "s", "angle", w, "x") == math.pi and not w  # a rounded pi
    assert script_radians(4.0, "s", "angle", w, "x") == pytest.approx(4.0 - 2 * math.pi) and "4 rad" in w[0]
    with pytest.raises(ScriptError, match=r"s: swing = 90 looks like degrees; give radians \(90 deg = 1\.5708 rad\)"):
        script_radians(90.0, "s", "swing", [], "x")


def test_a_pose_table_gives_the_qa_whose_forward_pose_it_is(model, rng):
    for _ in range(5):
        qa = model.qa_lower + (0.25 + 0.5 * rng.random(4)) * (model.qa_upper - model.qa_lower)
        qa[0] = rng.uniform(-1.0, 1.0)
        p = ep.bucket_pose(model, qa)
        got = script_pose(model, {"x": p.x, "z": p.z, "angle": p.angle, "swing": p.swing}, "s")
        q = ep.bucket_pose(model, got)  # forward kinematics of the answer: the pose asked for
        np.testing.assert_allclose([q.x, q.z, q.angle, q.swing], [p.x, p.z, p.angle, p.swing], atol=1e-8)
        np.testing.assert_array_equal(script_pose(model, {"qa": qa.tolist()}, "s"), qa)
    with pytest.raises(ScriptError, match=r"the strokes look like mm"):
        script_pose(model, {"qa": [0.0, 900.0, 900.0, 900.0]}, "s")
    with pytest.raises(ScriptError, match=r"give either qa"):
        script_pose(model, {"qa": [0, 0, 0, 0], "x": 1.0}, "s")


def test_overrides_far_from_the_machine_name_the_likely_unit(model):
    w: list[str] = []
    check_overrides(model, Limits(relief_pressure=0.9 * model.hydraulics.relief_pressure), "s:", w)
    assert not w
    check_overrides(model, Limits(relief_pressure=1.1 * model.hydraulics.relief_pressure), "s:", w)
    assert "above the machine's own" in w[0]
    bar = model.hydraulics.relief_pressure / 1e5
    with pytest.raises(ScriptError, match=rf"relief_pressure = {bar:g} Pa .* it looks like bar"):
        check_overrides(model, Limits(relief_pressure=bar), "s:", [])


def test_script_re_exports_the_values_names():
    assert script.ScriptError is ScriptError and script.OVERRIDE_RANGE
