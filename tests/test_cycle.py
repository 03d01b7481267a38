"""Motion scripts and the cycle planner: validation, chaining, payload, save/load."""

from __future__ import annotations

import csv
import json
import logging
import math
import re
from dataclasses import replace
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
    # the circuit's reserve each phase was planned with is recorded (the script's default: the full limits)
    assert c.hydraulics["reserve"] == 1.0 and c.hydraulics["reserves"] == dict.fromkeys(
        ["dig", "lift", "dump", "return"], 1.0
    )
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
    assert rows[0][:3] == ["t_s", "phase", "qa_swing_rad"]  # column names end in their SI unit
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


def test_impossible_volume_fails_honestly(model):
    # a script cannot ask for more than the bucket holds (test_min_volume_above_capacity), but code can
    s = load_script(model)
    dig = replace(s.phases[0], limits=replace(s.phases[0].limits, min_volume=40.0))
    c = plan_cycle(model, replace(s, phases=(dig, *s.phases[1:])), mode="min-torque")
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
    # the pose to edit is named once plan_cycle passes the script's labels; generic before
    assert not lift.success and re.search(
        r"(the start pose|\[dig\] end \(= \[lift\] start\)) breaks 'clearance'", lift.message
    )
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


# ---- implausible input (issue 10, section 3) ---------------------------------------------------------------
DUMP_END = "end = { x = 5.8, z = 3.8, angle = -1.3, swing = 1.5708 }"


def _raises(tmp_path, model, edits, *parts):
    text = (model.folder / "cycle.toml").read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(ScriptError) as info:
        load_script(model, p)
    msg = str(info.value)
    assert str(p) in msg
    for part in parts:
        assert part in msg, f"{part!r} not in {msg!r}"
    return msg


def test_shipped_script_loads_without_warnings(model, caplog):
    with caplog.at_level(logging.WARNING):
        s = load_script(model)
    assert s.warnings == () and not caplog.records
    assert [(p.start_label, p.end_label) for p in s.phases] == [
        ("[dig] start", "[dig] end (= [lift] start)"),
        ("[dig] end (= [lift] start)", "[lift] end (= [dump] start)"),
        ("[lift] end (= [dump] start)", "[dump] end (= [return] start)"),
        ("[dump] end (= [return] start)", "[return] end"),
    ]


@pytest.mark.parametrize(
    ("old", "new", "parts"),
    [
        (
            LIFT_END,
            "end = { x = 5.8, z = 3.8, angle = -2.7, swing = 90 }",
            ["[lift] end: swing = 90", "90 deg = 1.5708 rad"],
        ),
        (
            DUMP_END,
            "end = { x = 5.8, z = 3.8, angle = -74.5, swing = 1.5708 }",
            ["[dump] end: angle = -74.5", "-1.3003 rad"],
        ),
        (LIFT_END, "end = { qa = [90.0, 1.2, 0.5, 1.2] }", ["[lift] end: qa[0] (swing) = 90", "= 1.5708 rad"]),
        ("swing = 1.5708 ", "swing = 90.0 ", ["[truck]: truck swing = 90 looks like degrees", "1.5708 rad"]),
    ],
)
def test_angles_in_degrees_are_refused(tmp_path, model, old, new, parts):
    _raises(tmp_path, model, [(old, new)], "looks like degrees; give radians", *parts)


def test_angles_beyond_pi_wrap_with_a_warning(tmp_path, model, caplog):
    """Truck on the right given as 270 deg = 4.7124 rad: legitimate, the machine swings -90 deg; warned."""
    text = (model.folder / "cycle.toml").read_text().replace("swing = 1.5708", "swing = 4.7124")
    p = tmp_path / "s.toml"
    p.write_text(text)
    with caplog.at_level(logging.WARNING, logger="excavator_pin.cycle"):
        s = load_script(model, p)
    assert len(s.warnings) == 2  # [lift] end and [dump] end (the truck's swing is a direction: no warning)
    for w, where in zip(s.warnings, ("[lift] end", "[dump] end")):
        assert f"{p}: {where}: swing = 4.7124 rad is outside -pi .. pi; taken as -1.5708 rad" in w
        assert "swinging the other way" in w and "4.7124 deg = 0.0822 rad" in w
    assert [r.getMessage() for r in caplog.records] == list(s.warnings)
    assert s.phases[1].end[0] == pytest.approx(4.7124 - 2 * math.pi)
    # a rounded pi is not worth a warning
    ret = "end = { x = 7.6, z = 0.3, angle = -1.75, swing = 0.0 }"
    s = load_script(model, _script(tmp_path, model, lambda t: t.replace(ret, ret.replace("0.0 }", "-3.1416 }"))))
    assert s.phases[3].end[0] == pytest.approx(-math.pi) and s.warnings == ()


@pytest.mark.parametrize(
    ("old", "new", "where"),
    [
        ("# min_volume = 1.275", "min_volume = 2.0", "[constraints] min_volume = 2 m3"),
        ("[lift]\n", "[dig.constraints]\nmin_volume = 1.5\n\n[lift]\n", "[dig.constraints] min_volume = 1.5 m3"),
    ],
)
def test_min_volume_above_capacity(tmp_path, model, old, new, where):
    cap = f"heaped capacity {model.bucket.capacity:g} m3"
    _raises(tmp_path, model, [(old, new)], where, cap, f"give min_volume <= {model.bucket.capacity:g} m3")


def test_a_truck_on_the_machine_is_refused(tmp_path, model):
    msg = _raises(
        tmp_path,
        model,
        [("distance = 6.0 ", "distance = 4.0 ")],
        "[truck]: the box's near side is 2.75 m from the swing axis",
        "tail swing radius 3.49 m",
        "give distance >= 4.74 m",
    )
    assert "[dump]" not in msg  # the placement is reported first


def _load_centre_planar(model, qa):
    """Soil centroid (radius, swing) by the planar route: tip + R(angle) (c - tip), bucket-frame (x, z)."""
    from excavator_pin.kinematics import bucket_pose

    bp = bucket_pose(model, qa)
    c = np.array(model.bucket.soil_centroid)[[0, 2]] - np.array(model.bucket.outline[0])  # outline[0] is the tip
    ca, sa = math.cos(bp.angle), math.sin(bp.angle)
    return bp.x + ca * c[0] - sa * c[1], bp.swing


def test_dump_beside_the_truck_is_refused(tmp_path, model):
    # the dump ends swung 0.6 rad short of the truck
    msg = _raises(
        tmp_path,
        model,
        [(DUMP_END, DUMP_END.replace("1.5708", "0.9708"))],
        "[dump] end (= [return] start): the bucket's load",
        "outside the truck's box",
        "move that pose over the box or correct [truck]",
        "leave out the [truck] table",
    )
    s = load_script(model)
    qa = s.phases[2].end.copy()
    qa[0] = 0.9708
    r, th = _load_centre_planar(model, qa)
    t = s.truck
    u, v = r * math.cos(th - t["swing"]) - t["distance"], r * math.sin(th - t["swing"])
    du, dv = max(0.0, abs(u) - t["box_width"] / 2), max(0.0, abs(v) - t["box_length"] / 2)
    got = float(re.search(r"is ([0-9.]+) m outside", msg).group(1))
    assert got == pytest.approx(math.hypot(du, dv), abs=0.006)
    assert f"radius {r:.2f} m" in msg
    # a truck too far: the lift's end (the dump's start) already misses it
    _raises(tmp_path, model, [("distance = 6.0 ", "distance = 9.5 ")], "[lift] end (= [dump] start): the bucket's load")

    # without a truck, dumping anywhere (a spoil pile) is fine
    def no_truck(t):
        a, b = t.index("[truck]"), t.index("[options]")
        return t[:a] + t[b:].replace(DUMP_END, DUMP_END.replace("1.5708", "0.9708"))

    s = load_script(model, _script(tmp_path, model, no_truck))
    assert s.truck == {} and s.warnings == ()


def test_labels_name_the_pose_to_edit(tmp_path, model):
    """What plan_cycle reports once it passes PhaseSpec labels: the dig's end is the pose to raise, in metres."""
    from excavator_pin.cycle import phase_client
    from excavator_pin.planner import solve_min_torque
    from excavator_pin.spline import BoundaryConditions

    p = _script(tmp_path, model, lambda t: t.replace("[dump]\n", "[lift.constraints]\nclearance = 0.5\n\n[dump]\n"))
    s = load_script(model, p)
    lift = s.phases[1]
    client = phase_client(model, "lift", s, lift.start, lift.end, limits=lift.limits)
    r = solve_min_torque(
        client,
        BoundaryConditions(lift.start, lift.end),
        lift.tf,
        options=s.options,
        start_label=lift.start_label,
        end_label=lift.end_label,
    )
    m = re.search(r"\[dig\] end \(= \[lift\] start\) breaks 'clearance' by ([0-9.]+) m \(outline point \d", r.message)
    assert not r.success and m, r.message
    low = float(np.min(client.evaluate(lift.start[None], np.zeros((1, 4)), np.zeros((1, 4)), False).extra["clearance"]))
    assert float(m.group(1)) == pytest.approx(0.5 - low, abs=1e-3)


# ---- the new-user bad-input sweep (benchmarks/qa_bad_input.py) ------------------------------------------------
DIG_START = "start = { x = 7.6, z = 0.3, angle = -1.75, swing = 0.0 }"


@pytest.mark.parametrize(
    ("edits", "parts"),
    [
        ([(DIG_START, DIG_START.replace("7.6", '"7.6"'))], ["[dig] start", "x = '7.6'", "numbers without quotes"]),
        ([("tf = 5.5", "tf = 5500")], ["[lift] tf = 5500 s", "looks like ms", "5.5 s"]),
        ([("# relief_pressure = 34.3e6", "relief_pressure = 343.0")], ["[constraints] relief_pressure", "bar", "Pa"]),
        ([("# max_total_flow = 8.0e-3", "max_total_flow = 480.0")], ["max_total_flow", "L/min", "0.008 m3/s"]),
        ([("# power_limit = 135e3", "power_limit = 135.0")], ["power_limit", "kW"]),
        (
            [("# min_volume = 1.275", "swing_speed = 10.01")],
            ["[constraints] swing_speed", "rpm"],
        ),
        (
            [(DIG_START, DIG_START.replace("z = 0.3", "z = -2.0"))],
            ["[dig] start", "2.00 m under the ground", "[terrain]"],
        ),
    ],
)
def test_implausible_script_values(tmp_path, model, edits, parts):
    _raises(tmp_path, model, edits, *parts)


def test_an_override_above_the_machine_warns(tmp_path, model, caplog):
    p = _script(tmp_path, model, lambda t: t.replace("# relief_pressure = 34.3e6", "relief_pressure = 40e6"))
    with caplog.at_level(logging.WARNING):
        s = load_script(model, p)
    assert s.limits.relief_pressure == 40e6
    assert any("above the machine's own" in w and "relief_pressure" in w for w in s.warnings)


def test_script_paths_that_are_not_scripts(tmp_path, model, model_copy):
    with pytest.raises(ScriptError, match="is a folder, expected a motion script"):
        load_script(model, tmp_path)
    with pytest.raises(ScriptError, match="this is a machine.toml: pass its folder as --model"):
        load_script(model, model.folder / "machine.toml")
    (model_copy / "cycle.toml").unlink()
    from excavator_pin import load_model

    with pytest.raises(ScriptError, match="has no default motion script cycle.toml; give one with --script"):
        load_script(load_model(model_copy))


def test_broken_result_folders_are_named(tmp_path, min_torque_cycle):
    import shutil

    good = tmp_path / "good"
    min_torque_cycle.save(good)

    def broken(name, fn):
        d = tmp_path / name
        shutil.copytree(good, d)
        fn(d)
        return d

    def cut_npz(d):
        (d / "result.npz").write_bytes((d / "result.npz").read_bytes()[:1000])

    def two_phases(d):
        data = json.loads((d / "result.json").read_text())
        data["phases"] = data["phases"][:2]
        (d / "result.json").write_text(json.dumps(data))

    def no_mode(d):
        (d / "result.json").write_text(json.dumps({"phases": []}))

    def short_arrays(d):
        with np.load(d / "result.npz") as z:
            arrays = {k: z[k] for k in z.files}
        arrays["p1_qa"] = arrays["p1_qa"][:3]
        np.savez(d / "result.npz", **arrays)

    from excavator_pin.errors import ExcavatorPinError

    with pytest.raises(ExcavatorPinError, match=r"result\.json: is a file; give the result folder"):
        CycleResult.load(good / "result.json")
    for name, fn, pattern in (
        ("cut", cut_npz, r"result\.npz: not readable \(truncated"),
        ("two", two_phases, r"field 'phases': expected the phases \['dig', 'lift', 'dump', 'return'\]"),
        ("nomode", no_mode, "not a planned cycle"),
        ("short", short_arrays, "phase 'lift': arrays of unequal length"),
    ):
        d = broken(name, fn)
        with pytest.raises(ExcavatorPinError, match=pattern) as info:
            CycleResult.load(d)
        assert name in str(info.value)


def test_qa_out_of_range_and_missing_soil_file_name_the_entry(tmp_path, model):
    _raises(
        tmp_path, model, [(DIG_START, "start = { qa = [0.0, 2.5, 0.4, 0.8] }")], "qa[1], the boom stroke (m), = 2.5"
    )
    _raises(tmp_path, model, [('preset = "loam"', 'file = "mysoil.json"')], "[soil] file = 'mysoil.json'", "not found")


def test_phase_flags_come_from_the_results_field_and_survive_save_and_load(tmp_path, min_torque_cycle):
    """cycle.phase_flags reads PhaseResult.flags (set by the solvers), not the message text."""
    import copy

    from excavator_pin.cycle import phase_flags

    c = copy.deepcopy(min_torque_cycle)
    lift = c.phases[1]
    lift.message = "a message that mentions not proven minimal and not a minimum time"
    assert phase_flags(lift) == []  # words in a message are no flag
    lift.flags = ("not proven minimal",)
    c.phases[2].success = False
    assert phase_flags(lift) == ["not proven minimal"] and phase_flags(c.phases[2]) == ["FAILED"]
    c.save(tmp_path)
    data = json.loads((tmp_path / "result.json").read_text())
    assert [p["flags"] for p in data["phases"]] == [[], ["not proven minimal"], ["FAILED"], []]
    back = CycleResult.load(tmp_path)
    assert [p.flags for p in back.phases] == [(), ("not proven minimal",), (), ()]
    assert [phase_flags(p) for p in back.phases] == [[], ["not proven minimal"], ["FAILED"], []]
    # a result folder written before the flags were a field: the summary has no "flags"
    for p in data["phases"]:
        del p["flags"]
    data["phases"][1]["message"] = "converged; all constraints hold on the dense re-check grid"
    data["phases"][3]["message"] = "not a minimum time: no limit is active at 4.500 s; ..."
    (tmp_path / "result.json").write_text(json.dumps(data))
    old = CycleResult.load(tmp_path)
    assert [p.flags for p in old.phases] == [(), (), (), ("not a minimum time",)]


def test_plan_cycle_runs_with_the_scripts_blas_threads(model, monkeypatch):
    """The whole cycle (between the phases' solves too) runs with ``[options] blas_threads`` BLAS threads, and the
    process's own setting is given back."""
    from threadpoolctl import threadpool_info

    import excavator_pin.cycle as cyc

    def blas():
        return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")

    seen = []
    monkeypatch.setattr(cyc, "_plan_loaded", lambda *a: seen.append(blas()) or "planned")
    before = blas()
    script = load_script(model, None)
    assert plan_cycle(model, script, "min-torque") == "planned"
    assert seen == [script.options.blas_threads] == [1]
    assert blas() == before
