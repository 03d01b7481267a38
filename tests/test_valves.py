"""The dynamic circuit's regeneration valves against the planner's steady state and against the physics.

A single cylinder with a mass and a constant load, its spool held open (:func:`simulate_cylinder`), runs to
constant speed through the dynamic circuit; there it must draw the pump flow and regenerate the flow of the
planner's steady-state circuit (:func:`~excavator_pin.circuit.circuit_state` at the same load and speed):

* arm in below the regeneration cut-off (a light and a medium load, half and full opening): the share ``rho``
  of the rod flow goes to the head; the pressures obey the valve's physics (rod ``regen_loss`` above the head,
  the cylinder's force balance), computed here by hand;
* arm in with a load above the cut-off: the cut valve closes it, flow and pressures are the planner's;
* boom lower: the head -> rod regeneration, flow and the holding head pressure as the planner's;
* a regeneration valve never passes oil from the low to the high pressure (``Q dp >= 0``).
"""

from __future__ import annotations

import numpy as np
import pytest

from excavator_pin.circuit import circuit_state
from excavator_pin.circuitspec import circuit_spec
from excavator_pin.openloop import simulate_cylinder
from excavator_pin.valves import Circuit, ValveParameters

#: stated tolerance of the steady state against the planner's: pump and regenerated flow (relative)
TOL_FLOW = 0.02
TOL_REGEN = 0.05


@pytest.fixture(scope="module")
def circ(model):
    return Circuit(model, circuit_spec(model), ValveParameters())


def _steady(model, circ, i, u, force, t_end=1.5):
    run = simulate_cylinder(circ, i, u, force, 3000.0, 0.3 * circ.S[i], t_end)
    v = run.v[-1]
    assert abs(run.v[-1] - run.v[-11]) < 1e-2 * abs(v)  # constant speed (within 1 % over the last 0.1 s)
    tau, qd, qa = np.zeros(4), np.zeros(4), np.zeros(4)
    tau[1 + i], qd[1 + i], qa[1 + i] = force, v, run.s[-1]
    st = circuit_state(model, tau[None], qd[None], "power", qa=qa[None])
    return run, st, 2 * i + (0 if v > 0 else 1)


@pytest.mark.parametrize(("u", "force"), [(0.6, 0.0), (0.6, 30e3), (0.6, 60e3), (1.0, 30e3)])
def test_arm_in_regenerates_the_planners_share(model, circ, u, force):
    run, st, f = _steady(model, circ, 1, u, force)
    assert run.regen_gate[-1] > 0.99
    assert run.q_line[-1] == pytest.approx(st.function_flow[0, f], rel=TOL_FLOW)
    assert run.q_regen[-1] == pytest.approx(st.regen_flow[0, f], rel=TOL_REGEN)
    # the pump flow is the opening's share of the spool's flow (the compensated meter-in)
    assert run.q_line[-1] == pytest.approx(u * circ.spec.spool_flow["arm_in"], rel=2e-3)
    # the physics of the valve, by hand: the rod sits regen_loss above the head (within the differential
    # valve's band), and p_h A_h - p_r A_r balances the load and the friction
    dp = run.p_rod[-1] - run.p_head[-1]
    assert dp == pytest.approx(circ.spec.regen_loss, abs=2 * circ.par.regen_band)
    fric = st.friction[0, 2]
    p_h = (force + fric + dp * circ.Ar[1]) / (circ.Ah[1] - circ.Ar[1])
    assert run.p_head[-1] == pytest.approx(p_h, rel=0.01)
    # and the planner's steady state has the same chamber pressures (its rod regen_loss above the head too)
    assert run.p_head[-1] == pytest.approx(st.p_head[0, 1], rel=0.03, abs=0.05e6)
    assert run.p_rod[-1] == pytest.approx(st.p_rod[0, 1], rel=0.03, abs=0.05e6)


def test_arm_in_above_the_cutoff_does_not_regenerate(model, circ):
    force = 250e3  # head pressure about 14 MPa without regeneration > regen_cutoff (10.3 MPa)
    assert force / circ.Ah[1] > 1.2 * circ.spec.regen_cutoff
    run, st, f = _steady(model, circ, 1, 1.0, force)
    assert run.regen_gate[-1] < 1e-3 and run.q_regen[-1] < 1e-3 * run.q_line[-1]
    assert st.regen_flow[0, f] < 1e-3 * st.function_flow[0, f]
    assert run.q_line[-1] == pytest.approx(st.function_flow[0, f], rel=TOL_FLOW)
    assert run.p_head[-1] == pytest.approx(st.p_head[0, 1], rel=0.03)
    assert run.p_rod[-1] == pytest.approx(st.p_rod[0, 1], abs=0.03 * st.p_head[0, 1])


def test_boom_lower_regenerates_from_the_head(model, circ):
    run, st, f = _steady(model, circ, 0, -0.6, 150e3)
    assert run.v[-1] < 0
    assert run.q_regen[-1] == pytest.approx(st.regen_flow[0, f], rel=TOL_REGEN)
    assert run.q_line[-1] == pytest.approx(st.function_flow[0, f], rel=TOL_REGEN)
    assert run.p_head[-1] == pytest.approx(st.p_head[0, 0], rel=0.02)
    assert abs(run.p_rod[-1] - st.p_rod[0, 0]) < 0.1e6


def test_regeneration_never_flows_uphill(model, circ, rng):
    n = 400
    s = rng.uniform(0.1, 0.9, (n, 3)) * circ.S
    p_h, p_r = rng.uniform(-0.2e6, 20e6, (n, 3)), rng.uniform(-0.2e6, 20e6, (n, 3))
    u = rng.uniform(-1.0, 1.0, (n, 4))
    pa = np.full(n, 0.3e6)
    fl = circ.flows(s, p_h, p_r, pa, pa, np.full((n, 2), 25e6), u)
    assert np.all(fl["q_regen_ext"] * (p_r - p_h) >= 0) and np.all(fl["q_regen_ret"] * (p_h - p_r) >= 0)
    # the check valves: against a reverse drop of 0.2 MPa or more, less than 1e-3 of the rated flow leaks back
    rev_e, rev_r = (p_h - p_r) >= 0.2e6, (p_r - p_h) >= 0.2e6
    assert np.all(np.abs(fl["q_regen_ext"][rev_e]) < 1e-3 * circ.q_reg_ext.max())
    assert np.all(np.abs(fl["q_regen_ret"][rev_r]) < 1e-3 * circ.q_reg_ret.max())
    # only arm in (extension) and boom lower (retraction) regenerate, each with its spool
    assert np.all(fl["q_regen_ext"][:, [0, 2]] == 0) and np.all(fl["q_regen_ret"][:, [1, 2]] == 0)
    assert np.all(fl["q_regen_ext"][u[:, 2] <= 0, 1] == 0) and np.all(fl["q_regen_ret"][u[:, 1] >= 0, 0] == 0)
    # a regenerated flow is at most the passage's rated flow at its opening
    assert np.all(fl["q_regen_ext"][:, 1] <= 1.001 * circ.q_reg_ext[1] * np.maximum(u[:, 2], 0))
    assert np.all(fl["q_regen_ret"][:, 0] <= 1.001 * circ.q_reg_ret[0] * np.maximum(-u[:, 1], 0))
    # and it passes the rated flow (within the compensator's smoothing) once the drop exceeds regen_loss
    big = (p_r[:, 1] - p_h[:, 1] > 3 * circ.regen_dp) & (p_h[:, 1] < 0.5 * circ.regen_cutoff) & (u[:, 2] > 0)
    big &= p_h[:, 1] - (p_r[:, 1] - circ.spec.return_pressure) * circ.Ar[1] / circ.Ah[1] < 0.8 * circ.regen_cutoff
    np.testing.assert_allclose(fl["q_regen_ext"][big, 1], circ.q_reg_ext[1] * u[big, 2], rtol=0.06)


def test_steady_power_balance_with_regeneration(model, circ):
    """At constant speed the pumps' power goes into the load, friction and the valves' losses, each >= 0:
    meter-in (compensator and orifice), the regeneration passage, the rod return and the return line."""
    i, force = 1, 30e3
    run, _, _ = _steady(model, circ, i, 0.6, force)
    s = np.full(3, 0.5) * circ.S
    s[i] = run.s[-1]
    p_ret = circ.spec.return_pressure
    ph, pr = np.full(3, p_ret), np.full(3, p_ret)
    ph[i], pr[i] = run.p_head[-1], run.p_rod[-1]
    ps = run.p_pump[-1]
    u = np.array([0.0, 0.0, 0.6, 0.0])
    fl = circ.flows(s, ph, pr, np.array(p_ret), np.array(p_ret), ps, u)
    v = run.v[-1]
    vel = np.zeros(4)
    vel[1 + i] = v
    friction = ph[i] * circ.Ah[i] - pr[i] * circ.Ar[i] - circ.efforts(ph, pr, p_ret, p_ret, vel)[1 + i]
    q_reg = fl["q_regen_ext"][i]
    q_tank = -fl["q_rod"][i] - q_reg  # the rod's outflow that does not regenerate
    pump = float(ps @ fl["q_pump"])
    losses = {
        "main relief": float(ps @ fl["q_main"]),
        "meter-in": float(ps @ fl["q_line"]) - ph[i] * fl["q_in"][2],
        "regeneration": q_reg * (pr[i] - ph[i]),
        "rod return": q_tank * (pr[i] - p_ret),
        "return line": q_tank * p_ret,
        "friction": friction * v,
    }
    assert all(x >= 0 for x in losses.values()), losses
    assert losses["regeneration"] == pytest.approx(q_reg * circ.spec.regen_loss, rel=0.1)
    assert pump == pytest.approx(force * v + sum(losses.values()), rel=0.01)
