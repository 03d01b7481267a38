"""Motion-script switches: [hydraulics] model / work_mode, [dig] fill; used by the phase clients, recorded in
the plan result (excavator_pin.script, excavator_pin.cycle.phase_client)."""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np
import pytest

from excavator_pin.circuit import actuator_flows, circuit_state
from excavator_pin.cycle import CycleResult, ScriptError, load_script, phase_client, plan_cycle


def _script(tmp_path: Path, model, head: str = "", dig: str = "") -> Path:
    """The default script with ``head`` prepended and ``dig`` lines added to its [dig] table."""
    text = (model.folder / "cycle.toml").read_text()
    if dig:
        text = text.replace("[dig]\n", f"[dig]\n{dig}\n", 1)
    p = tmp_path / "s.toml"
    p.write_text(head + "\n" + text)
    return p


def _client(model, script, name="dig"):
    spec = next(p for p in script.phases if p.name == name)
    return phase_client(model, name, script, spec.start, spec.end, payload=1500.0)


def test_defaults_are_the_machines(model):
    s = load_script(model)
    assert s.hydraulics is None and s.work_mode == "power" and s.dig_fill is True
    c = _client(model, s)
    assert c.hydraulics == "circuit" and c.work_mode == "power" and c.dig_fill is True  # the shipped machine's


def test_switches_reach_the_clients(tmp_path, model):
    s = load_script(model, _script(tmp_path, model, '[hydraulics]\nmodel = "table1"\n', "fill = false"))
    assert (s.hydraulics, s.dig_fill) == ("table1", False)
    assert all(_client(model, s, p.name).hydraulics == "table1" for p in s.phases)
    # the work mode changes the circuit's pump flow: economy runs the pumps slower, so a move takes longer
    power = load_script(model, _script(tmp_path, model, '[hydraulics]\nwork_mode = "power"\n'))
    eco = load_script(model, _script(tmp_path, model, '[hydraulics]\nmodel = "circuit"\nwork_mode = "economy"\n'))
    cp, ce = _client(model, power, "lift"), _client(model, eco, "lift")
    assert ce.work_mode == "economy" and ce.hydraulics == "circuit"
    spec = power.phases[1]
    assert ce.min_duration(spec.start, spec.end) > cp.min_duration(spec.start, spec.end) * 1.01


def test_dig_fill_switch_changes_the_dig(tmp_path, model):
    """With fill (the default) the dig carries the swept soil; with fill = false none (the paper's dig)."""
    full = load_script(model)
    paper = load_script(model, _script(tmp_path, model, dig="fill = false"))
    spec = full.phases[0]
    s = np.linspace(0.0, 1.0, 21)[:, None]
    via = np.vstack([spec.start, spec.via, spec.end])
    q = np.array([np.interp(s[:, 0], np.linspace(0, 1, len(via)), via[:, j]) for j in range(4)]).T
    v = np.gradient(q, axis=0) * 20 / spec.tf
    a = np.zeros_like(q)
    m_full = _client(model, full).evaluate(q, v, a, False).extra["payload"]
    m_paper = _client(model, paper).evaluate(q, v, a, False).extra["payload"]
    assert np.all(np.asarray(m_paper) == 0.0)
    assert np.max(m_full) > 100.0  # kg of soil in the bucket by the end of the sweep


@pytest.mark.parametrize(
    ("head", "dig", "message"),
    [
        ('[hydraulics]\nmodel = "table2"\n', "", r'\[hydraulics\] model = .table2.: expected "circuit" or "table1"'),
        ('[hydraulics]\nwork_mode = "eco"\n', "", r"\[hydraulics\] work_mode = .eco.: expected one of 'power'"),
        ("[hydraulics]\nmode = 1\n", "", r"\[hydraulics\] unknown keys \['mode'\]"),
        ('[hydraulics]\nmodel = "table1"\nwork_mode = "heavy"\n', "", r"Table-1 hydraulics have no work modes"),
        ("", 'fill = "yes"', r"\[dig\] fill = 'yes': expected true"),
        ("", "", None),
    ],
)
def test_bad_switches_are_refused(tmp_path, model, head, dig, message):
    p = _script(tmp_path, model, head, dig)
    if message is None:  # fill belongs to the dig only
        p.write_text(p.read_text().replace("[lift]\n", "[lift]\nfill = true\n", 1))
        message = r"\[lift\] unknown fields \['fill'\]"
    with pytest.raises(ScriptError, match=message) as exc:
        load_script(model, p)
    assert str(p) in str(exc.value)


def test_plan_cli_overrides_the_script(tmp_path, model):
    from excavator_pin.cli.planning import _script_with_hydraulics

    p = str(_script(tmp_path, model, '[hydraulics]\nwork_mode = "heavy"\n'))
    s = _script_with_hydraulics(model, argparse.Namespace(script=p, hydraulics=None, work_mode=None))
    assert (s.hydraulics, s.work_mode) == (None, "heavy")
    s = _script_with_hydraulics(model, argparse.Namespace(script=p, hydraulics="circuit", work_mode="economy"))
    assert (s.hydraulics, s.work_mode) == ("circuit", "economy")
    with pytest.raises(ScriptError, match=r"s.toml: \[hydraulics\] work_mode = 'heavy' with the Table-1"):
        _script_with_hydraulics(model, argparse.Namespace(script=p, hydraulics="table1", work_mode=None))


def test_a_plan_records_its_hydraulics_and_writes_the_circuits_pressures(tmp_path, model):
    """A min-torque plan in economy mode without dig fill: result.json says so, the phases' pressures, flows
    and power are the circuit's at that mode (recomputed from the stored efforts and rates), the CSV names
    the model in its header and has the pump columns, and all of it survives save and load."""
    head = '[hydraulics]\nmodel = "circuit"\nwork_mode = "economy"\n'
    result = plan_cycle(model, _script(tmp_path, model, head, "fill = false"), "min-torque")
    reserves = dict.fromkeys(["dig", "lift", "dump", "return"], 1.0)  # the circuit's rows at their full limits
    expected = {"model": "circuit", "work_mode": "economy", "dig_fill": False, "reserve": 1.0, "reserves": reserves}
    assert result.hydraulics == expected
    for p in result.phases:
        assert (p.hydraulics, p.work_mode) == ("circuit", "economy")
        st = circuit_state(model, p.tau_a, p.qa_dot, "economy", p.qa)
        np.testing.assert_allclose(p.p_head, st.p_head, rtol=1e-12, atol=1e-3)
        np.testing.assert_allclose(p.p_rod, st.p_rod, rtol=1e-12, atol=1e-3)
        np.testing.assert_allclose(p.flow, actuator_flows(st), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(p.power_total, st.hydraulic_power, rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(p.pump_pressure, st.pump_pressure, rtol=1e-12, atol=1e-3)
    out = tmp_path / "plan"
    result.save(out)
    summary = json.loads((out / "result.json").read_text())
    assert summary["hydraulics"] == expected
    assert {p["hydraulics"] for p in summary["phases"]} == {"circuit"}
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert "hydraulics circuit, work mode economy" in lines[0]
    header = next(csv.reader([lines[1]]))
    assert header[-4:] == ["pump_pressure_1_Pa", "pump_pressure_2_Pa", "pump_flow_1_m3_s", "pump_flow_2_m3_s"]
    back = CycleResult.load(out)
    assert back.hydraulics == result.hydraulics
    np.testing.assert_array_equal(back.phases[1].pump_flow, result.phases[1].pump_flow)
    assert back.phases[0].work_mode == "economy"


def test_phase_guess_runs_through_the_via_poses(model):
    """PhaseSpec.guess: start, the via poses in order, end; None for a phase without via poses."""
    script = load_script(model)
    dig, lift = script.phases[0], script.phases[1]
    g = dig.guess()
    assert len(dig.via) > 0 and g.shape == (len(dig.via) + 2, model.na)
    assert np.array_equal(g[0], dig.start) and np.array_equal(g[-1], dig.end)
    assert np.array_equal(g[1:-1], dig.via)
    assert len(lift.via) == 0 and lift.guess() is None
