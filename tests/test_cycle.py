"""Motion scripts and the cycle planner: validation, chaining, payload, save/load."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from excavator_pin.cycle import CycleResult, ScriptError, load_script, plan_cycle


@pytest.fixture(scope="module")
def min_torque_cycle(model):
    return plan_cycle(model, mode="min-torque")


def test_default_script_chains_phases(model):
    s = load_script(model)
    assert [p.name for p in s.phases] == ["dig", "lift", "dump", "return"]
    for a, b in zip(s.phases[:-1], s.phases[1:]):
        np.testing.assert_allclose(a.end, b.start)
    assert abs(s.phases[1].end[0] - 1.5708) < 1e-9  # swings about 90 deg to the truck
    assert len(s.phases[0].via) == 2


def test_min_torque_cycle(model, min_torque_cycle):
    c = min_torque_cycle
    assert c.success, [p.message for p in c.phases]
    dig, lift, _, ret = c.phases
    assert dig.swept_volume >= model.bucket.capacity * (1 - 1e-3)
    assert lift.min_clearance >= 0.05 - 1e-3 and ret.min_clearance >= 0.05 - 1e-3
    np.testing.assert_allclose(dig.qa[-1], lift.qa[0], atol=1e-9)
    assert c.duration == pytest.approx(sum(p.tf for p in c.phases))
    for p in c.phases:
        assert all(v <= 1 + 1e-3 for v in p.constraint_ratios.values())
    # the bucket passes above the truck's box (a constraint of every phase)
    assert all("truck" in p.constraint_ratios for p in c.phases)


def test_save_and_load(tmp_path, min_torque_cycle):
    min_torque_cycle.save(tmp_path)
    data = json.loads((tmp_path / "result.json").read_text())
    assert data["success"] and len(data["phases"]) == 4
    for key in (
        "tf",
        "objective",
        "avg_sq_torque",
        "constraint_ratios",
        "active_constraints",
        "swept_volume",
        "min_clearance",
        "iterations",
        "solve_time",
        "success",
        "message",
        "control_points",
    ):
        assert key in data["phases"][0]
    back = CycleResult.load(tmp_path)
    assert back.duration == pytest.approx(min_torque_cycle.duration)
    np.testing.assert_allclose(back.phases[2].tau_a, min_torque_cycle.phases[2].tau_a)
    with open(tmp_path / "trajectory.csv") as fh:
        rows = list(csv.reader(line for line in fh if not line.startswith("#")))
    assert rows[0][:3] == ["t", "phase", "qa_swing"]
    t = np.array([float(r[0]) for r in rows[1:]])
    assert np.all(np.diff(t) > 0) and t[-1] == pytest.approx(min_torque_cycle.duration)


def _script(tmp_path: Path, model, edit) -> Path:
    text = (model.folder / "cycle.toml").read_text()
    p = tmp_path / "s.toml"
    p.write_text(edit(text))
    return p


def test_script_errors(tmp_path, model):
    p = _script(tmp_path, model, lambda t: t.replace("[lift]\n", "[lift]\nspeed = 3\n"))
    with pytest.raises(ScriptError, match=r"\[lift\] unknown fields \['speed'\]"):
        load_script(model, p)
    p = _script(
        tmp_path,
        model,
        lambda t: t.replace("end = { x = 5.8, z = 3.8, angle = -2.7", "end = { x = 15.8, z = 3.8, angle = -2.7"),
    )
    with pytest.raises(ScriptError, match=r"\[lift\] end: unreachable pose"):
        load_script(model, p)
    p = _script(tmp_path, model, lambda t: t.replace('preset = "loam"', 'preset = "peat"'))
    with pytest.raises(ScriptError, match=r"\[soil\]"):
        load_script(model, p)
    p = _script(tmp_path, model, lambda t: t.replace("tf = 3.6", "tf = -1"))
    with pytest.raises(ScriptError, match=r"\[dump\] tf"):
        load_script(model, p)
    p = _script(tmp_path, model, lambda t: t.replace("box_height = 2.9", "box_height = -2.9"))
    with pytest.raises(ScriptError, match=r"\[truck\].*box_height"):
        load_script(model, p)
    with pytest.raises(ScriptError, match="not found"):
        load_script(model, tmp_path / "none.toml")


def test_per_phase_constraint_overrides(tmp_path, model):
    p = _script(tmp_path, model, lambda t: t.replace("[dump]\n", "[lift.constraints]\nclearance = 0.3\n\n[dump]\n"))
    s = load_script(model, p)
    assert s.phases[1].limits.clearance == 0.3
    assert s.phases[0].limits.clearance == 0.05 and s.phases[2].limits.clearance == 0.05
    p = _script(tmp_path, model, lambda t: t.replace("[dump]\n", "[lift.constraints]\npower_limit = -5\n\n[dump]\n"))
    with pytest.raises(ScriptError, match=r"\[lift.constraints\].*power_limit"):
        load_script(model, p)


def test_impossible_volume_fails_honestly(tmp_path, model):
    p = _script(tmp_path, model, lambda t: t.replace("# min_volume = 1.275", "min_volume = 40.0"))
    c = plan_cycle(model, p, mode="min-torque")
    assert not c.success and not c.phases[0].success
    assert "soil_volume" in c.phases[0].message


def test_direct_min_time_cycle(model):
    c = plan_cycle(model, mode="min-time-direct")
    assert c.success, [p.message for p in c.phases]
    assert c.mode == "min-time-direct"
    # it is a minimum-time plan: no phase slower than the script's min-torque durations
    for p, spec in zip(c.phases, load_script(model).phases):
        assert p.tf < spec.tf


def test_an_infeasible_phase_gives_a_result_not_an_exception(tmp_path, model):
    """min-time with a lift clearance the dig's end pose cannot meet: the cycle is returned, failed, with the reason."""
    p = _script(tmp_path, model, lambda t: t.replace("[dump]\n", "[lift.constraints]\nclearance = 0.5\n\n[dump]\n"))
    c = plan_cycle(model, p, mode="min-time")
    assert not c.success
    lift = c.phases[1]
    assert not lift.success and "the start pose breaks 'clearance'" in lift.message
    assert c.phases[2].success  # the other phases are still planned


LIFT_END = "end = { x = 5.8, z = 3.8, angle = -2.7, swing = 1.5708 }"


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (LIFT_END, 'end = { qa = ["a", 1.0, 0.5, 0.5] }', r"\[lift\] end: qa must be 4 numbers"),
        (LIFT_END, "end = { qa = [nan, 1.0, 0.5, 0.5] }", r"\[lift\] end: qa must be 4 finite numbers"),
        (LIFT_END, "end = { qa = [1.5, 1.2, 0.5, 1.2], x = 3.0 }", r"\[lift\] end: give either qa"),
        (LIFT_END, "end = { x = 5.8, z = 3.8, angel = -2.7 }", r"\[lift\] end: unknown keys \['angel'\]"),
        ('preset = "loam"', 'preset = ""', r"\[soil\] preset or file must be a non-empty string"),
        ("[terrain]\npoints", 'terrain = "flat"\n[terrainx]\npoints', r"unknown tables \['terrainx'\]"),
        ("control_points = 10 ", "control_points = 10.5 ", r"\[options\] control_points must be a whole number"),
        ("control_points = 10 ", "refin = 1\ncontrol_points = 10 ", r"\[options\] unknown keys \['refin'\]"),
        ("control_points = 10 ", "control_points = 3 ", r"s.toml: \[options\]: planner options out of range"),
        ("clearance = 0.05 ", "clearence = 0.05 ", r"\[constraints\] unknown keys \['clearence'\]"),
        ("tf = 3.6", "tf = inf", r"\[dump\] tf must be a positive duration"),
        ("[lift]\n", "[dig.constraints]\nclearance = 0.2\n\n[lift]\n", r"\[dig.constraints\] clearance"),
        ("distance = 6.0 ", "distance = 1.0 ", r"\[truck\].*cover the swing axis"),
        ("points = [[", "pionts = [[", r"\[terrain\] unknown keys \['pionts'\]"),
    ],
)
def test_more_script_errors(tmp_path, model, old, new, message):
    text = (model.folder / "cycle.toml").read_text()
    assert old in text
    p = _script(tmp_path, model, lambda t: t.replace(old, new, 1))
    with pytest.raises(ScriptError, match=message):
        load_script(model, p)


def test_top_level_values_must_be_tables(tmp_path, model):
    def edit(t):
        lines = t.splitlines()
        k = lines.index("[terrain]")
        del lines[k : k + 2]  # the [terrain] header and its points
        return 'terrain = "flat"\n' + "\n".join(lines)

    with pytest.raises(ScriptError, match=r"terrain must be a table \[terrain\], got 'flat'"):
        load_script(model, _script(tmp_path, model, edit))


def test_truck_defaults_fill_in(tmp_path, model):
    p = _script(tmp_path, model, lambda t: t.replace("box_width = 2.5\n", ""))
    s = load_script(model, p)
    assert s.truck["box_width"] == 2.5 and s.truck["clearance"] == 0.1  # stored complete
