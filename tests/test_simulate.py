"""Forward simulation: the rigid bodies, the chamber pressures and a planned phase, by independent routes.

* ``M_a`` (``dtau_dqa_ddot``) against columns of unit-acceleration inverse dynamics, and the forward
  dynamics against Pinocchio's ``constraintDynamics`` on the cut-open tree;
* a passive fall from rest (no hydraulics) conserves kinetic + potential energy (Pinocchio's energies of the
  tree state);
* a blocked cylinder with a constant inflow: ``dp/dt = beta Q / V`` by hand; the orifice law far from 0;
* the simulated run of a planned (min-torque) phase tracks within the stated tolerance, and its field log
  reads back with ``read_log`` and through ``compare``.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_qa
from scipy.integrate import solve_ivp

from excavator_pin.circuitspec import circuit_spec
from excavator_pin.dynamics import inverse_dynamics
from excavator_pin.logs import read_log, write_log
from excavator_pin.openloop import simulate_openings
from excavator_pin.outputs import dumps
from excavator_pin.simulate import SimulationOptions, forward_dynamics, simulate_cycle
from excavator_pin.valves import Circuit, ValveParameters, orifice_root


def _inner(model, rng, n):
    qa = random_qa(model, rng, n)
    return np.clip(qa, model.qa_lower + 0.1, model.qa_upper - 0.1)


def test_mass_matrix_matches_unit_accelerations(model, rng):
    for qa in _inner(model, rng, 3):
        qd = rng.normal(size=4) * 0.1
        kw = {"payload": 1500.0, "tip_force": np.array([-3e4, 2e4])}
        r = inverse_dynamics(model, qa, qd, np.zeros(4), derivatives=True, **kw)
        h = inverse_dynamics(model, qa, qd, np.zeros(4), **kw).tau_a
        cols = np.column_stack([inverse_dynamics(model, qa, qd, e, **kw).tau_a - h for e in np.eye(4)])
        np.testing.assert_allclose(r.dtau_dqa_ddot, cols, rtol=1e-9, atol=1e-6 * np.abs(cols).max())
        # and the forward dynamics inverts the inverse dynamics (with the force entering through dtau_dforce)
        acc = rng.normal(size=4) * 0.3
        tau = inverse_dynamics(model, qa, qd, acc, **kw).tau_a
        np.testing.assert_allclose(forward_dynamics(model, qa, qd, tau, **kw), acc, rtol=1e-7, atol=1e-9)


def test_forward_dynamics_matches_constraint_dynamics(model, rng):
    pm = model.pin_model
    data = pm.createData()
    cms = model.loop_constraint_models()
    cds = pin.StdVec_RigidConstraintData()
    for cm in cms:
        cds.append(cm.createData())
    pin.initConstraintDynamics(pm, data, cms, cds)
    prox = pin.ProximalSettings(1e-12, 1e-9, 50)
    for qa in _inner(model, rng, 3):
        qd = rng.normal(size=4) * [0.3, 0.1, 0.1, 0.1]
        hold = inverse_dynamics(model, qa, qd, np.zeros(4)).tau_a
        tau_a = hold + rng.normal(size=4) * [2e4, 5e4, 3e4, 1e4]
        acc = forward_dynamics(model, qa, qd, tau_a)
        r = inverse_dynamics(model, qa, qd, acc)
        tau = np.zeros(model.nv)
        tau[model.idx_a] = tau_a
        ddq = pin.constraintDynamics(pm, data, r.q, r.v, tau, cms, cds, prox)
        np.testing.assert_allclose(ddq[model.idx_a], acc, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(acc).max()))


def test_passive_fall_conserves_energy(model):
    """No hydraulics, no friction: released from rest, kinetic + potential energy stays constant."""
    pm = model.pin_model
    data = pm.createData()
    qa0 = model.qa_lower + 0.5 * (model.qa_upper - model.qa_lower)
    qa0[0] = 0.3

    def energy(y):
        r = inverse_dynamics(model, y[:4], y[4:], np.zeros(4))
        return pin.computeKineticEnergy(pm, data, r.q, r.v) + pin.computePotentialEnergy(pm, data, r.q)

    def rhs(t, y):
        return np.concatenate([y[4:], forward_dynamics(model, y[:4], y[4:], np.zeros(4))])

    y0 = np.concatenate([qa0, np.zeros(4)])
    sol = solve_ivp(rhs, (0.0, 0.25), y0, method="DOP853", rtol=1e-10, atol=1e-12)
    assert sol.status == 0
    moved = np.abs(sol.y[1:4, -1] - qa0[1:]).max()
    assert moved > 0.02  # it did fall
    assert np.all(sol.y[1:4, -1] > model.qa_lower[1:]) and np.all(sol.y[1:4, -1] < model.qa_upper[1:])
    e = np.array([energy(sol.y[:, k]) for k in range(0, sol.y.shape[1], max(1, sol.y.shape[1] // 8))])
    ke_end = energy(sol.y[:, -1]) - pin.computePotentialEnergy(
        pm, data, inverse_dynamics(model, sol.y[:4, -1], sol.y[4:, -1], np.zeros(4)).q
    )
    assert ke_end > 100.0  # joules of motion to conserve
    assert np.max(np.abs(e - e[0])) < 1e-6 * ke_end


def test_blocked_cylinder_pressure_rate_by_hand(model):
    spec = circuit_spec(model)
    par = ValveParameters()
    c = Circuit(model, spec, par)
    s = np.array([0.4, 0.7, 0.3])
    Q = 1.0e-3  # m^3/s into each head, valves otherwise closed, rods blocked
    fl = {
        "q_head": np.full(3, Q),
        "q_rod": np.zeros(3),
        "q_a": 0.0,
        "q_b": 0.0,
        "q_pump": np.zeros(2),
        "q_line": np.zeros(2),
        "q_main": np.zeros(2),
    }
    p = np.full(3, 5e6)
    dph, dpr, *_ = c.pressure_rates(s, np.zeros(3), 0.0, p, p, 1e6, 1e6, np.full(2, 2e6), fl)
    for i, cyl in enumerate(model.cylinders):
        V = 0.1 * cyl.head_area * cyl.stroke + 1.0e-3 + cyl.head_area * s[i]  # dead volume + the stroke's
        assert dph[i] == pytest.approx(1.0e9 * Q / V, rel=1e-12)
    np.testing.assert_array_equal(dpr, 0.0)
    # with the spools closed the chamber is blocked: no valve flow (only the smoothing's tails, < 1 mL/s)
    out = c.flows(s, p, p, np.array(1e6), np.array(1e6), np.full(2, 20e6), np.zeros(4))
    assert np.abs(out["q_head"]).max() < 1e-6 and np.abs(out["q_rod"]).max() < 1e-6
    # a fully open compensated section passes its rated inlet flow when the pump is well above the load; one
    # section alone: every priority throttle open
    u = np.array([0.0, 1.0, 0.0, 0.0])
    out = c.flows(s, p, np.full(3, 0.3e6), np.array(0.0), np.array(0.0), np.full(2, 25e6), u)
    assert out["q_in"][1] == pytest.approx(c.cap_ext[0], rel=2e-3)
    np.testing.assert_array_equal(out["throttle"], 1.0)
    # the orifice law away from dp = 0
    assert orifice_root(np.array(5e6), 860.0, 0.05e6) == pytest.approx(math.sqrt(2 * 5e6 / 860.0), rel=1e-4)


def test_post_compensated_valves_share_in_proportion(model):
    """Proportional sharing: arm in and bucket curl open on lines below their highest load + the compensator's
    drop: both sections see the same metering drop, so their flows are in the ratio of their openings' areas
    (the rule of share_flows); with priority the swing's rank throttles arm in off the line it lacks."""
    spec = circuit_spec(model)
    c = Circuit(model, spec, ValveParameters(), sharing="proportional")
    s = np.array([0.4, 0.7, 0.3])
    p_h = np.array([3e6, 12e6, 10e6])
    u = np.array([0.0, 0.0, 0.6, 0.9])
    out = c.flows(s, p_h, np.full(3, 0.3e6), np.array(0.3e6), np.array(0.3e6), np.full(2, 12.8e6), u, 0.5)
    q_arm, q_bucket = out["q_in"][2], out["q_in"][3]
    assert q_arm > 0 and q_bucket > 0
    # (to 0.5 %: the LS signal weighs each load by its opening, u^2 / (u^2 + 1e-4), 3.6 kPa low at u = 0.6)
    assert q_arm / q_bucket == pytest.approx(0.6 * c.a_in_ext[1] / (0.9 * c.a_in_ext[2]), rel=5e-3)
    # the same drop of 0.8 MPa < 1.6 MPa: each flow sqrt(0.8 / 1.6) of its compensated flow (up to smoothing)
    # (the meter-in orifice passes the spool's pump flow; arm in's regeneration adds to the head's inflow)
    assert q_arm == pytest.approx(0.6 * spec.spool_flow["arm_in"] * math.sqrt(0.5), rel=0.01)
    # priority: the swing at 12 MPa on pump 2 and the line there 0.8 MPa above it: arm in's pump-2 half shut
    cp = Circuit(model, spec, ValveParameters(), sharing="priority")
    u = np.array([1.0, 0.0, 0.6, 0.0])
    out = cp.flows(s, p_h, np.full(3, 0.3e6), np.array(12e6), np.array(0.3e6), np.array([20e6, 12.8e6]), u, 0.5)
    thr = out["throttle"]  # sections: swing A, B, boom raise, arm in, bucket curl, ...
    assert thr[3, 1] == 0.0 and thr[3, 0] == 1.0 and thr[0, 1] == 1.0
    assert out["q_in"][2] == pytest.approx(0.5 * 0.6 * spec.spool_flow["arm_in"], rel=2e-3)  # its pump-1 half


@pytest.fixture(scope="module")
def swing_arm_runs(model):
    """Swing and arm in fully open together from rest (2 s): they ask for more than the pumps give."""
    qa0 = model.qa_lower + 0.5 * (model.qa_upper - model.qa_lower)
    qa0[0] = 0.0
    alone = simulate_openings(model, qa0, [1.0, 0.0, 0.0, 0.0], 2.0)
    prio = simulate_openings(model, qa0, [1.0, 0.0, 1.0, 0.0], 2.0, sharing="priority")
    prop = simulate_openings(model, qa0, [1.0, 0.0, 1.0, 0.0], 2.0, sharing="proportional")
    none = simulate_openings(model, qa0, [1.0, 0.0, 1.0, 0.0], 2.0, sharing="priority", priority=())
    return alone, prio, prop, none


def test_swing_priority_keeps_the_swing_speed(model, swing_arm_runs):
    alone, prio, prop, none = swing_arm_runs
    w_alone, w_prio, w_prop = alone.qa_dot[-1, 0], prio.qa_dot[-1, 0], prop.qa_dot[-1, 0]
    assert w_alone > 0.5  # it accelerates (at its relief) for the whole run
    # with swing priority the swing keeps its speed (the arm in, moving the bucket in, lowers its inertia)
    assert w_prio >= 0.95 * w_alone
    # without priority it falls behind: post-compensated, it shares pump 2 with arm in; pre-compensated without
    # a priority valve (the simulator before), the light arm in takes the flow and the swing at its relief starves
    assert w_prop < 0.8 * w_prio
    assert none.qa_dot[-1, 0] < 0.5 * w_prio
    # the arm pays for it: slower with priority
    assert prio.qa_dot[-1, 2] < 0.8 * prop.qa_dot[-1, 2]
    # saturated, the swing's pump (2) gives its torque-limited flow; pump 1 feeds only arm in's half of its spool
    # flow (the regeneration valve gives the head the rest), at most; the lines pass it on (compressibility aside)
    spec = circuit_spec(model)
    for run in (prio, prop):
        q_lim = np.minimum(spec.pump_flow_max("power"), spec.hydraulic_power_limit("power") / run.p_pump[-1].sum())
        assert run.q_pump[-1, 1] == pytest.approx(q_lim, rel=0.02)
        assert run.q_pump[-1, 0] <= 1.02 * min(0.5 * spec.spool_flow["arm_in"], q_lim)
        np.testing.assert_allclose(run.q_line[-1], run.q_pump[-1], rtol=0.03)
    # from 0.5 s on the swing draws at least the flow it gets without priority
    late = prio.t >= 0.5
    assert np.all(prio.q_in[late, 0] >= 0.98 * prop.q_in[late, 0])


@pytest.fixture(scope="module")
def planned(model):
    from excavator_pin.cycle import plan_cycle

    return plan_cycle(model, mode="min-torque")


@pytest.fixture(scope="module")
def simulated(model, planned):
    return simulate_cycle(model, planned, SimulationOptions(phases=("dump",), wall_limit=120.0))


#: stated tracking tolerance of the min-torque plan's dump (m, rad): well inside the verdict's 50 mm / 2 deg
TRACK_STROKE, TRACK_SWING = 0.02, math.radians(1.0)


def test_planned_phase_tracks(simulated):
    s = simulated
    assert s.finished and not s.failed, s.reasons
    assert np.all(s.stroke_error_max < TRACK_STROKE), s.stroke_error_max
    assert s.swing_error_max < TRACK_SWING
    for name, (peak, setting) in s.peaks.items():
        assert peak < setting, name
    assert s.pump_energy > 0
    d = s.to_dict()
    assert d["verdict"] == "tracked" and set(d["tracking_mm"]) == {"boom", "arm", "bucket"}


def test_a_planned_cycle_with_a_reserve_tracks(model, tmp_path):
    """The whole default cycle, planned by min-time-direct with a hydraulic reserve of 0.75 ([constraints]
    reserve: pressures and pump torque at most 75 % of their limits), survives the dynamic circuit: every stroke
    within 50 mm, the swing within 2 deg, no relief opens. (At reserve 1 the same plan fails to track: the swing
    relief opens while the lift brakes; docs/circuit.md.)"""
    from excavator_pin.cycle import load_script, plan_cycle
    from excavator_pin.model import default_model_path

    text = (default_model_path() / "cycle.toml").read_text()
    assert "\nclearance = " in text
    script = tmp_path / "cycle.toml"
    script.write_text(text.replace("\nclearance = ", "\nreserve = 0.75\nclearance = ", 1))
    planned = plan_cycle(model, load_script(model, script), mode="min-time-direct")
    assert planned.success, planned.failure
    s = simulate_cycle(model, planned, SimulationOptions(wall_limit=300.0))
    assert s.finished and not s.failed, s.reasons
    assert np.all(s.stroke_error_max < 0.05), s.stroke_error_max
    assert s.swing_error_max < math.radians(2.0)
    for name, (peak, setting) in s.peaks.items():
        assert peak < setting, name


def test_cli_reports_failure_to_track(planned, tmp_path):
    """A tolerance the run cannot meet: FAILED-to-track in the JSON and exit status 1; bad input: 2."""
    from excavator_pin.cli import main

    folder = tmp_path / "plan"
    planned.save(folder)
    args = ["simulate", str(folder), "--phases", "dump", "--tolerance", "0.001", "--json"]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main([*args, "--log", str(tmp_path / "run.csv")])
    assert rc == 1
    d = json.loads(buf.getvalue())
    assert d["verdict"] == "FAILED-to-track" and any("stroke error" in r for r in d["reasons"])
    assert read_log(tmp_path / "run.csv").phase[0] == "dump"
    assert main(["simulate", str(tmp_path / "nowhere")]) == 2
    assert main(["simulate", str(folder), "--phases", "dig,flight"]) == 2
    foreign = tmp_path / "notes.csv"
    foreign.write_text("a,b\n1,2\n")
    assert main(["simulate", str(folder), "--log", str(foreign)]) == 2
    assert foreign.read_text() == "a,b\n1,2\n"


def _fake_clock(monkeypatch, step: float = 1e-3) -> None:
    """``time.perf_counter`` in the simulator advances ``step`` s per reading (a deterministic guard)."""
    import excavator_pin.simulate as simulate

    clock = {"t": 0.0}

    def fake() -> float:
        clock["t"] += step
        return clock["t"]

    monkeypatch.setattr(simulate.time, "perf_counter", fake)


def test_wall_time_guard(model, planned, monkeypatch):
    """A run stopped before its first output sample: nothing is measured, so every figure is NaN (JSON null),
    the verdict is UNFINISHED (not FAILED-to-track), ``failed`` stays True (not a pass) and the guard's
    seconds are printed with their digits."""
    _fake_clock(monkeypatch)
    s = simulate_cycle(model, planned, SimulationOptions(phases=("dump",), wall_limit=1e-3))
    assert not s.finished and s.failed and "wall-time guard of 0.001 s" in s.reasons[0]
    assert s.verdict == "UNFINISHED" and len(s.reasons) == 1
    d = json.loads(dumps(s.to_dict()))
    assert d["verdict"] == "UNFINISHED" and d["failed"] and not d["finished"]
    assert d["duration_s"] is None and d["phases_not_reached"] == ["dump"]
    assert all(e["max"] is None and e["rms"] is None for e in d["tracking_mm"].values())
    assert d["swing_deg"]["max"] is None and d["pump_energy_kJ"] is None
    assert all(e["peak"] is None and e["setting"] > 0 for e in d["peak_pressure_MPa"].values())


def test_wall_time_guard_keeps_the_samples_reached(model, planned, monkeypatch):
    """A guard that fires part-way (a deterministic fake clock: 1 ms per reading): the samples before it are
    kept and are those of the whole run (the same steps as an unguarded run), the figures cover them, and a run
    whose reached part tracks is UNFINISHED; the text says what was not reached."""
    from excavator_pin.cli.hydraulic import _simulation_lines

    opt = SimulationOptions(phases=("dump",), wall_limit=120.0)
    full = simulate_cycle(model, planned, opt)
    _fake_clock(monkeypatch)
    part = simulate_cycle(model, planned, replace(opt, wall_limit=0.3))
    assert not part.finished and part.verdict == "UNFINISHED", part.reasons
    n = len(part.t)
    assert 0 < n < len(full.t)
    np.testing.assert_array_equal(part.t, full.t[:n])
    np.testing.assert_allclose(part.qa, full.qa[:n], rtol=0, atol=1e-12)
    err = np.max(np.abs(full.qa[:n, 1:] - full.qa_plan[:n, 1:]), axis=0)
    np.testing.assert_allclose(part.stroke_error_max, err, rtol=1e-12)
    d = part.to_dict()
    assert d["duration_s"] == pytest.approx(part.t[-1]) and d["planned_duration_s"] == pytest.approx(full.t[-1])
    text = "\n".join(_simulation_lines(d, model.name, "plan", "min-torque", 50.0))
    assert "over the samples reached" in text and f"{d['duration_s']:.2f} s of" in text


def test_integrate_matches_solve_ivp():
    """The step loop that keeps the samples reached gives solve_ivp's own samples (a stiff linear system)."""
    from scipy.integrate import solve_ivp

    from excavator_pin.simulate import _integrate

    A = np.array([[-1.0, 0.0, 0.0], [1.0, -1e3, 0.0], [0.0, 2.0, -10.0]])

    def rhs(t, y):
        return A @ y + np.array([np.sin(t), 0.0, 1.0])

    y0 = np.array([1.0, 0.0, -1.0])
    t_eval = np.arange(0.0, 2.0 + 1e-9, 0.01)
    opt = SimulationOptions()
    atol = np.full(3, 1e-6)
    ref = solve_ivp(rhs, (0.0, 2.0), y0, method="LSODA", t_eval=t_eval, rtol=opt.rtol, atol=atol, max_step=0.01)
    T, Y, status, _ = _integrate(rhs, 2.0, y0, t_eval, opt, atol)
    assert status == 0 and ref.status == 0
    np.testing.assert_array_equal(T, ref.t)
    np.testing.assert_array_equal(Y, ref.y.T)


def test_cli_prints_not_reached(planned, tmp_path, monkeypatch):
    """``simulate --wall-limit``: "not reached" in the text, null in --json, UNFINISHED, exit status 1."""
    from excavator_pin.cli import main

    _fake_clock(monkeypatch)
    folder = tmp_path / "plan"
    planned.save(folder)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["simulate", str(folder), "--phases", "dump", "--wall-limit", "0.0005"])
    text = buf.getvalue()
    assert rc == 1
    assert "UNFINISHED (not a pass): unfinished: the wall-time guard of 0.0005 s" in text, text
    assert "FAILED-to-track" not in text and " 0.0 mm" not in text and "0.00 MPa" not in text
    assert "boom    max not reached" in text and "dump not reached" in text
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["simulate", str(folder), "--phases", "dump", "--wall-limit", "0.0005", "--json"])
    d = json.loads(buf.getvalue())
    assert rc == 1 and d["verdict"] == "UNFINISHED" and d["tracking_mm"]["boom"]["max"] is None


def test_log_reads_back_and_compares(model, simulated, tmp_path):
    from excavator_pin.cli import main

    path = tmp_path / "sim.csv"
    write_log(simulated.field_log(model), path)
    log = read_log(path, model)
    assert len(log) == len(simulated.t)
    np.testing.assert_allclose(log.qa[:, 1:], simulated.qa[:, 1:], atol=6e-6)  # strokes written in 0.01 mm
    np.testing.assert_allclose(log.p_head, np.maximum(simulated.p_head, 0), rtol=1e-5, atol=1.0)
    assert set(log.phase) == {"dump"}
    assert main(["compare", "--log", str(path), "--soil", "loam", "--out", str(tmp_path / "cmp")]) == 0


def test_cli_simulates_a_moved_result_with_its_own_script(model, planned, simulated, tmp_path, monkeypatch, capsys):
    """A result folder holding its script (``script.toml``, as a library query writes it), moved elsewhere and
    simulated from a current directory holding another ``script.toml`` (clay): the folder's loam script is
    used, so the dump's payload is the loam one (the same run as in memory), not the clay one."""
    import dataclasses
    import shutil

    from excavator_pin.cli import main
    from excavator_pin.model import default_model_path

    text = (default_model_path() / "cycle.toml").read_text()
    result = dataclasses.replace(planned, script="script.toml", provenance={**planned.provenance, "script": None})
    first = tmp_path / "lib" / "q"
    result.save(first)
    (first / "script.toml").write_text(text)
    moved = tmp_path / "elsewhere" / "q"
    moved.parent.mkdir()
    shutil.move(first, moved)
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    (cwd / "script.toml").write_text(text.replace('preset = "loam"', 'preset = "clay"', 1))
    monkeypatch.chdir(cwd)
    capsys.readouterr()
    assert main(["simulate", str(moved), "--phases", "dump", "--json", "--wall-limit", "120"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["pump_energy_kJ"] == pytest.approx(simulated.pump_energy / 1e3, rel=1e-6)
    (moved / "script.toml").unlink()
    assert main(["simulate", str(moved), "--phases", "dump"]) == 2  # never the cwd's file
    assert "motion script" in capsys.readouterr().err


def test_cli_refuses_non_consecutive_phases(planned, tmp_path, capsys):
    """``--phases dig,dump`` would join the dig's end to the dump's start (a jump read as a tracking failure):
    refused with exit 2 by simulate and by ``plan --reserve auto --track-phases`` before any planning."""
    from excavator_pin.cli import main

    folder = tmp_path / "plan"
    planned.save(folder)
    capsys.readouterr()
    assert main(["simulate", str(folder), "--phases", "dig,dump"]) == 2
    assert "not consecutive" in capsys.readouterr().err
    assert main(["simulate", str(folder), "--phases", "return,dig"]) == 2
    out = tmp_path / "ra"
    assert main(["plan", "--mode", "min-time-direct", "--reserve", "auto", "--track-phases", "dig,dump",
                 "--out", str(out)]) == 2  # fmt: skip
    assert "--track-phases" in capsys.readouterr().err and not out.exists()
