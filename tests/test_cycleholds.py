"""The dig's end pose held with the load, checked before any phase is planned (:mod:`excavator_pin.cycleholds`).

A machine whose boom cylinders are far too small (bore 50 mm in place of 140 mm, a copy of the shipped model)
cannot hold a bucket of soil at the dig's end: the dig fails at once (no iteration, no duration search) with a
message saying so, and the figure it names agrees with the boom head pressure computed by hand from the
inverse dynamics (the holding force over the head area). The shipped machine passes the check.
"""

from __future__ import annotations

import math
import re
import shutil
import time

import numpy as np
import pytest

import excavator_pin as ep
from excavator_pin.circuitspec import circuit_spec
from excavator_pin.cycle import load_script, plan_cycle
from excavator_pin.cycleholds import least_payload, unheld_dig_end
from excavator_pin.dynamics import inverse_dynamics


def _weak_model(tmp_path, bore: float = 0.05, rod: float = 0.035) -> ep.ExcavatorModel:
    """The shipped model with a boom cylinder of ``bore`` / ``rod`` (m; two cylinders, areas to match)."""
    dst = tmp_path / "weak"
    shutil.copytree(ep.default_model_path(), dst)
    path = dst / "machine.toml"
    text = path.read_text()
    i = text.index('name = "boom"')
    j = text.index("[[cylinder]]", i)
    seg = text[i:j]
    seg = re.sub(r"\nbore = [0-9.]+", f"\nbore = {bore}", seg, count=1)
    seg = re.sub(r"\nrod = [0-9.]+", f"\nrod = {rod}", seg, count=1)
    seg = re.sub(r"head_area = [0-9.e-]+", f"head_area = {2 * math.pi * bore**2 / 4:.9f}", seg, count=1)
    seg = re.sub(r"rod_area = [0-9.e-]+", f"rod_area = {2 * math.pi * (bore**2 - rod**2) / 4:.9f}", seg, count=1)
    path.write_text(text[:i] + seg + text[j:])
    return ep.load_model(dst)


def test_shipped_machine_holds_its_load(model):
    assert unheld_dig_end(model, load_script(model)) is None


def test_weak_machine_fails_the_dig_at_once(tmp_path):
    weak = _weak_model(tmp_path)
    script = load_script(weak)
    t0 = time.process_time()
    res = plan_cycle(weak, script, mode="min-time")
    cpu = time.process_time() - t0
    dig, lift = res.phases[0], res.phases[1]
    assert not res.success and not dig.success and dig.iterations == 0
    assert dig.message.startswith("the machine cannot hold the load at [dig] end (= [lift] start)"), dig.message
    assert "'pressure'" in dig.message and "boom head" in dig.message
    assert not lift.success and lift.iterations == 0 and "no trajectory can work" in lift.message
    assert cpu < 20.0  # no duration search (it took 24 s before); four end-pose checks and re-checks

    # the ratio named against the hand-computed boom head pressure holding the payload at rest
    ratio = float(re.search(r"boom head[^;]*; ratio ([0-9.]+)", dig.message).group(1))
    m = least_payload(weak, script)
    assert m == pytest.approx(weak.bucket.capacity * script.soil.gamma)
    q = script.phases[1].start
    tau = inverse_dynamics(weak, q, np.zeros(4), np.zeros(4), payload=m).tau_a
    boom = weak.cylinders[0]
    p_head = tau[1] / boom.head_area  # holding: the rod side at tank (0 Pa gauge), the force on the head side
    assert tau[1] > 0
    assert "port relief" in dig.message
    # the ratio is the head pressure over the port relief's setting (within the circuit's back pressure, 1 %)
    assert p_head / ratio == pytest.approx(circuit_spec(weak).port_relief, rel=0.01)


def test_a_positional_limit_of_the_lift_is_not_a_holding_failure(model, tmp_path):
    """A lift clearance its start pose cannot meet (5 m) is the lift's own failure, not the dig's: only the
    efforts' rows count for holding the load; the lift's own end-pose check still names the clearance."""
    from excavator_pin.recheck import _endpoint_violations
    from excavator_pin.spline import BoundaryConditions

    text = ep.default_model_path().joinpath("cycle.toml").read_text()
    path = tmp_path / "clear.toml"
    path.write_text(text.replace("[dump]", "[lift.constraints]\nclearance = 5.0\n\n[dump]", 1))
    script = load_script(model, path)
    assert unheld_dig_end(model, script) is None
    from excavator_pin.cycle import phase_client

    lift = script.phases[1]
    client = phase_client(model, "lift", script, lift.start, lift.end, payload=least_payload(model, script),
                          limits=lift.limits)  # fmt: skip
    broken = _endpoint_violations(client, BoundaryConditions(lift.start, lift.end), script.options.margin)
    assert any("'clearance'" in m for m in broken)
