"""The simulated plan's inputs (excavator_pin.simplan): which motion script a result is simulated with, which
phase lists a simulation accepts, and the valve feedforward against the dynamic circuit run open loop."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from excavator_pin.circuitspec import circuit_spec
from excavator_pin.errors import ExcavatorPinError
from excavator_pin.model import default_model_path
from excavator_pin.openloop import simulate_cylinder
from excavator_pin.provenance import file_sha256
from excavator_pin.simplan import SimPlan, check_phases, plan_script
from excavator_pin.simulate import SimulationOptions
from excavator_pin.valves import Circuit, ValveParameters


def _script_text(soil: str) -> str:
    text = (default_model_path() / "cycle.toml").read_text()
    assert 'preset = "loam"' in text
    return text.replace('preset = "loam"', f'preset = "{soil}"', 1)


def test_the_result_folders_own_script_wins_over_the_cwd(model, tmp_path, monkeypatch):
    """A library query result names ``script.toml`` (its own copy, no recorded hash): the folder's file is
    used from any current directory, and a same-named file in the cwd (another soil) is not."""
    folder = tmp_path / "moved" / "query"
    folder.mkdir(parents=True)
    (folder / "script.toml").write_text(_script_text("loam"))
    cwd = tmp_path / "elsewhere"
    cwd.mkdir()
    (cwd / "script.toml").write_text(_script_text("clay"))
    monkeypatch.chdir(cwd)
    result = SimpleNamespace(script="script.toml", provenance={"script": None})
    loam = plan_script(model, result, folder)
    clay = plan_script(model, result, None)  # in memory: the path as given (here the cwd's clay file)
    assert loam.path.resolve() == (folder / "script.toml").resolve()
    assert loam.soil.gamma != clay.soil.gamma  # the two files really differ in soil
    # a result folder without its script: refused, the cwd's file is never taken
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ExcavatorPinError, match="not found"):
        plan_script(model, result, empty)


def test_the_recorded_path_and_hash(model, tmp_path, monkeypatch):
    """``plan --script my.toml``: result.json names the relative path, the provenance its absolute path and
    hash. From another cwd the recorded path is found; an edited script is refused naming both paths."""
    planned_from = tmp_path / "y" / "my.toml"
    planned_from.parent.mkdir()
    planned_from.write_text(_script_text("loam"))
    result = SimpleNamespace(
        script="my.toml", provenance={"script": {"path": str(planned_from), "sha256": file_sha256(planned_from)}}
    )
    folder = tmp_path / "y" / "r"
    folder.mkdir()
    cwd = tmp_path / "x"
    cwd.mkdir()
    (cwd / "my.toml").write_text(_script_text("clay"))
    monkeypatch.chdir(cwd)
    assert plan_script(model, result, folder).path.resolve() == planned_from.resolve()
    planned_from.write_text(_script_text("sand"))
    with pytest.raises(ExcavatorPinError) as err:
        plan_script(model, result, folder)
    assert str(planned_from) in str(err.value) and "differs" in str(err.value)
    # the folder's own copy is checked against the recorded hash too
    (folder / "my.toml").write_text(_script_text("clay"))
    with pytest.raises(ExcavatorPinError, match="differs"):
        plan_script(model, result, folder)
    (folder / "my.toml").write_text(_script_text("loam"))
    assert plan_script(model, result, folder).path.resolve() == (folder / "my.toml").resolve()


@pytest.mark.parametrize("phases", [("dig", "dump"), ("return", "dig"), ("lift", "dig"), ("dig", "dig"), ()])
def test_non_consecutive_phases_are_refused(phases):
    with pytest.raises(ExcavatorPinError):
        check_phases(phases, "--phases")
    with pytest.raises(ExcavatorPinError):
        SimulationOptions(phases=phases)


def test_consecutive_phases_are_accepted():
    for phases in (("dig",), ("return",), ("lift", "dump"), ("dig", "lift", "dump", "return")):
        assert SimulationOptions(phases=list(phases)).phases == phases
    with pytest.raises(ExcavatorPinError, match="dig,dump are not consecutive"):
        check_phases(["dig", "dump"], "--track-phases")


def _steady_phase(model, i: int, v: float, force: float, s0: float, n: int = 101, T: float = 1.0):
    """A planned phase (the attributes SimPlan reads) that moves cylinder i at the constant rate v against a
    constant effort, the other actuators at rest mid-range."""
    t = np.linspace(0.0, T, n)
    qa = np.tile(model.qa_mid, (n, 1))
    qa[:, 1 + i] = s0 + v * t
    qd = np.zeros((n, 4))
    qd[:, 1 + i] = v
    tau = np.zeros((n, 4))
    tau[:, 1 + i] = force
    return SimpleNamespace(phase="return", t=t, qa=qa, qa_dot=qd, tau_a=tau, tf=T)


#: arm in (extension) loads, N: resisting (the regeneration's differential valve holds the rod regen_loss
#: above the head), overrunning (the meter-out holds the arm, the rod's oil leaving by it and the regeneration
#: passage) and above the regeneration's cut-off
ARM_IN_LOADS = [0.0, 30e3, 60e3, -60e3, -150e3, 250e3]


@pytest.mark.parametrize("force", ARM_IN_LOADS)
def test_arm_in_feedforward_gives_the_planned_speed(model, force):
    """The feedforward opening of a steady arm in, held open loop on the dynamic circuit's cylinder (a 3 t
    mass, openloop.simulate_cylinder), runs at the planned speed within 1.5 % and at the planned chamber
    pressures; sizing the meter-out from the plan's rod pressure alone (regen_loss above the head while it
    regenerates) under-opened it: 0.27 / 0.16 / 0.13 instead of 0.40 at 0 / 30 / 60 kN, the arm 32-68 % slow."""
    circ = Circuit(model, circuit_spec(model), ValveParameters())
    v, s0 = 0.2, 0.3 * circ.S[1]
    result = SimpleNamespace(phases=[_steady_phase(model, 1, v, force, s0)], script="", provenance={})
    plan = SimPlan(model, result, circ)
    k = len(plan.t) // 2
    u = plan.u_ff[k, 2]
    assert 0.0 < u < 1.0
    run = simulate_cylinder(circ, 1, u, force, 3000.0, s0, 2.0)
    assert abs(run.v[-1] - run.v[-11]) < 1e-2 * v  # constant speed over the last 0.1 s
    assert run.v[-1] == pytest.approx(v, rel=0.015)
    st = plan.state
    p_ref = max(st.p_head[k, 1], st.p_rod[k, 1])
    assert run.p_head[-1] == pytest.approx(st.p_head[k, 1], abs=0.03 * p_ref + 0.1e6)
    if force < 250e3:  # below the cut-off: the rod sits regen_loss above the head, or holds the overrunning arm
        assert run.regen_gate[-1] > 0.99
        assert run.p_rod[-1] == pytest.approx(st.p_rod[k, 1], abs=0.03 * p_ref + 0.1e6)
