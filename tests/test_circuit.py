"""The steady-state circuit (excavator_pin.circuit): hand calculations, gradients, the Table-1 mode."""

from __future__ import annotations

import inspect
import math
import shutil

import numpy as np
import pytest

from excavator_pin.circuit import (
    circuit_constraints,
    circuit_state,
    share_flows,
    table1_constraints,
)
from excavator_pin.circuitspec import circuit_spec
from excavator_pin.constraints import ExcavatorPhaseClient
from excavator_pin.errors import ModelError
from excavator_pin.hydraulics import cylinder_pressures, pump_flows, total_power
from excavator_pin.model import default_model_path, load_model
from excavator_pin.modelfiles import _circuit_lines

CLEAN = {  # no friction, no back-pressure, no cushion: pressures follow from the forces alone
    "friction_coulomb": [0.0, 0.0, 0.0],
    "friction_viscous": [0.0, 0.0, 0.0],
    "swing_friction": [0.0, 0.0],
    "meter_out_loss": 0.0,
    "return_pressure": 0.0,
    "cushion_length": 0.0,
}


def _variant(tmp_path, circuit: dict | None, model: str = "circuit"):
    """The shipped 30 t model with its [circuit] table replaced (None: no table, all defaults)."""
    src = default_model_path()
    dst = tmp_path / "m"
    shutil.copytree(src, dst)
    text = (dst / "machine.toml").read_text()
    text = text.split("\n# Hydraulic circuit")[0].rstrip("\n") + "\n"
    text = text.replace('model = "circuit"', f'model = "{model}"')
    (dst / "machine.toml").write_text(text + "".join(_circuit_lines(circuit or {})))
    return load_model(dst)


@pytest.fixture(scope="module")
def shipped():
    return load_model()


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    return _variant(tmp_path_factory.mktemp("clean"), CLEAN)


def _row(out, name: str) -> np.ndarray:
    return out.ratios[:, out.names.index(name)]


def _one(model, tau, v, **kw):
    return circuit_constraints(model, np.array([tau], float), np.array([v], float), **kw)


# ---------------------------------------------------------------------------- the spec
def test_defaults_follow_the_design_rules(tmp_path):
    m = _variant(tmp_path, None, model="table1")
    s = circuit_spec(m)
    h = m.hydraulics
    assert s.model == "table1"
    assert s.engine_speed["power"] == pytest.approx(2000 * 2 * math.pi / 60)
    assert s.pump_torque_limit == pytest.approx(0.95 * h.engine_power / s.engine_speed["power"])
    assert s.pump_flow_max("power") == pytest.approx(h.pump_flow)  # displacement from pump_flow at power mode
    assert s.port_relief == pytest.approx(1.1 * h.relief_pressure)
    assert s.pumps["boom_raise"] == (0, 1) and s.pumps["swing"] == (1,) and s.pumps["bucket_dump"] == (0,)
    assert s.spool_flow["arm_in"] == pytest.approx(2 * h.pump_flow)
    assert s.coulomb[0] == pytest.approx(0.01 * m.cylinders[0].head_area * h.relief_pressure)
    assert s.sources["ls_margin"].startswith("[rule]")
    assert s.sharing == "priority" and s.priority == (("swing",),)  # the swing-priority valve
    # table1 is the default answer of circuit_constraints for this model
    out = _one(m, [1e4, 1e5, 5e4, 2e4], [0.1, 0.1, 0.1, 0.1])
    assert out.kinds[0] == "pressure" and "total_flow" in out.kinds


def test_shipped_model_is_the_calibrated_circuit(shipped):
    s = circuit_spec(shipped)
    assert s.model == "circuit"
    assert s.engine_speed["power"] == pytest.approx(2100 * 2 * math.pi / 60, rel=1e-4)
    assert s.spool_flow["boom_raise"] == pytest.approx(5.6e-3)
    assert s.sources["spool_flow.boom_raise"] == "[machine.toml]"


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ({"ls_margin": -1.0}, "'ls_margin'"),
        ({"pumps": {"swing": [3]}}, "'pumps'.swing"),
        ({"spool_flow": {"boom_up": 1e-3}}, "unknown functions ['boom_up']"),
        ({"regeneration": {"bucket_curl": 0.5}}, "known: arm_in, boom_lower"),
        ({"engine_speed": {"power": 2100.0}}, "'engine_speed'.power"),
        ({"friction_coulomb": [1.0, 2.0]}, "'friction_coulomb'"),
        ({"sharing": "first-come"}, "'sharing'"),
        ({"priority": ["swing", "boom_up"]}, "unknown functions ['boom_up']"),
    ],
)
def test_bad_circuit_values_name_the_field(tmp_path, extra, message):
    # checked by load_model (not on first use), naming the file, the table and the key
    with pytest.raises(ModelError, match=r"machine.toml: \[circuit\]") as exc:
        _variant(tmp_path, extra)
    assert message in str(exc.value)


def test_bad_model_kind(tmp_path):
    with pytest.raises(ModelError, match=r"machine.toml: \[hydraulics\] field 'model'"):
        _variant(tmp_path, {}, model="table2")


# ---------------------------------------------------------------------------- hand calculations
def test_single_function_pq_hyperbola_and_ls_margin(clean):
    """Bucket curl alone (both pumps): p_h = F / A_h, pump pressure = p_h + margin, flow and torque rows."""
    s = circuit_spec(clean)
    c = clean.cylinders[2]
    F, v = 150e3, 0.25
    out = _one(clean, [0, 0, 0, F], [0, 0, 0, v])
    st = circuit_state(clean, np.array([[0, 0, 0, F]]), np.array([[0, 0, 0, v]]))
    p_h = F / c.head_area
    Q = c.head_area * v
    assert st.p_head[0, 2] == pytest.approx(p_h, abs=P_TOL)
    assert st.pump_pressure[0] == pytest.approx([p_h + s.ls_margin] * 2, abs=0.12e6)
    assert st.pump_flow[0] == pytest.approx([Q / 2, Q / 2], rel=2e-3)  # the others' smoothed flows at rest
    qmax, W = s.pump_flow_max("power"), s.hydraulic_power_limit("power")
    assert _row(out, "pumps 1+2 flow")[0] == pytest.approx(Q / (2 * qmax), rel=2e-3)
    assert _row(out, "pumps 1+2 torque")[0] == pytest.approx((p_h + s.ls_margin) * Q / W, rel=0.02)
    assert _row(out, "bucket_curl spool flow")[0] == pytest.approx(Q / s.spool_flow["bucket_curl"], rel=1e-3)
    assert _row(out, "bucket inlet + LS margin (main relief)")[0] == pytest.approx(
        (p_h + s.ls_margin) / s.main_relief, abs=1e-3
    )
    # on the hyperbola: the largest flow at this pressure is W / (p1 + p2) per pump
    assert st.hydraulic_power[0] == pytest.approx((p_h + s.ls_margin) * Q, rel=0.02)
    assert st.pump_torque[0] == pytest.approx(st.hydraulic_power[0] / (s.eta_v * s.eta_hm * s.engine_speed["power"]))


P_TOL = 0.06e6  # the smooth pressure floor: at most P_EPS / 2 high


def test_ls_pump_pressure_is_the_highest_load(clean):
    """Arm in (both pumps) at a high load and bucket curl (both pumps) at a low one: both pumps at the arm's."""
    s = circuit_spec(clean)
    arm, bucket = clean.cylinders[1], clean.cylinders[2]
    Fa, Fb = 0.5 * s.regen_cutoff * arm.head_area * 4, 40e3  # arm above the regeneration cut-off
    st = circuit_state(clean, np.array([[0, 0, Fa, Fb]]), np.array([[0, 0, 0.2, 0.2]]))
    p_arm = Fa / arm.head_area
    assert st.p_head[0, 2] == pytest.approx(Fb / bucket.head_area, abs=P_TOL)
    assert st.pump_pressure[0] == pytest.approx([p_arm + s.ls_margin] * 2, abs=0.12e6)
    # the bucket's compensator throttles the difference: the hydraulic power exceeds the useful power
    useful = (p_arm + s.ls_margin) * arm.head_area * 0.2 + (
        Fb / bucket.head_area + s.ls_margin
    ) * 0.2 * bucket.head_area
    assert st.hydraulic_power[0] > useful


def test_hall_rows_route_confluence(clean):
    """Boom lower (pump 1), swing (pump 2), bucket curl (both): pump rows and the total row."""
    s = circuit_spec(clean)
    boom, bucket = clean.cylinders[0], clean.cylinders[2]
    Vr = clean.swing.volume_per_radian
    tau = [0.0, -20e3, 0.0, 20e3]  # boom lowering on its pump (no regeneration: the rod side pulls)
    v = [0.5, -0.1, 0.0, 0.1]
    out = _one(clean, tau, v)
    qmax = s.pump_flow_max("power")
    q1 = boom.rod_area * 0.1
    q2 = Vr * 0.5 / s.eta_motor
    q12 = bucket.head_area * 0.1
    assert _row(out, "pump 1 flow")[0] == pytest.approx(q1 / qmax, rel=0.02)
    assert _row(out, "pump 2 flow")[0] == pytest.approx(q2 / qmax, rel=0.01)
    assert _row(out, "pumps 1+2 flow")[0] == pytest.approx((q1 + q2 + q12) / (2 * qmax), rel=0.01)
    st = circuit_state(clean, np.array([tau]), np.array([v]))
    assert st.pump_flow[0].sum() == pytest.approx(q1 + q2 + q12, rel=0.01)
    assert abs(st.pump_flow[0, 0] - st.pump_flow[0, 1]) < 1e-3 * q12  # balanced through the merged function


def test_regeneration_arm_in(clean):
    """Arm in at a light load: the pump supplies (A_h - rho A_r) v; the rod's oil passes into the head, so the
    rod sits dp above it (p_r = p_h + dp, the valve throttling the rest's return to tank): p_h (A_h - A_r) =
    F + dp A_r."""
    s = circuit_spec(clean)
    arm = clean.cylinders[1]
    rho, dp = s.regeneration["arm_in"], s.regen_loss
    F, v = 10e3, 0.3
    st = circuit_state(clean, np.array([[0, 0, F, 0]]), np.array([[0, 0, v, 0]]))
    i = 2  # arm_in in FUNCTIONS
    assert st.function_flow[0, i] == pytest.approx((arm.head_area - rho * arm.rod_area) * v, rel=1e-3)
    assert st.regen_flow[0, i] == pytest.approx(rho * arm.rod_area * v, rel=1e-3)
    p_h = (F + dp * arm.rod_area) / (arm.head_area - arm.rod_area)
    assert st.p_head[0, 1] == pytest.approx(p_h, abs=P_TOL)
    assert st.p_rod[0, 1] == pytest.approx(p_h + dp, abs=P_TOL)  # oil flows rod -> head: the rod is higher
    assert st.p_rod[0, 1] > st.p_head[0, 1]
    # above the cut-off the regeneration closes
    F_hi = 2 * s.regen_cutoff * arm.head_area
    st = circuit_state(clean, np.array([[0, 0, F_hi, 0]]), np.array([[0, 0, v, 0]]))
    assert st.regen_flow[0, i] < 1e-3 * rho * arm.rod_area * v  # the smooth gate: 20 widths past the cut-off
    assert st.p_head[0, 1] == pytest.approx(F_hi / arm.head_area, rel=1e-3)


@pytest.mark.parametrize("F", [0.0, 30e3, 60e3])
def test_regeneration_arm_in_power_by_hand(shipped, F):
    """Arm in regenerating on the shipped machine (friction, back-pressure): the pumps deliver (A_h - rho A_r) v
    at the head pressure of the valve's physics, p_h = (F + F_f + dp A_r) / (A_h - A_r), plus the LS margin,
    and the reported hydraulic power is that flow times that pressure; its bookkeeping (energy.motion_energy)
    puts dp rho A_r v into the regeneration path and the rod's return to tank at p_h + dp into the meter-out,
    every loss >= 0 (with the rod below the head, as before 6b4e743, the regeneration path came out < 0)."""
    from excavator_pin.energy import motion_energy

    s = circuit_spec(shipped)
    arm = shipped.cylinders[1]
    Ah, Ar = arm.head_area, arm.rod_area
    rho, dp, vel, T = s.regeneration["arm_in"], s.regen_loss, 0.25, 2.0
    Ff = s.coulomb[1] * math.tanh(vel / (0.5 * s.stribeck_velocity)) + s.viscous[1] * vel
    p_h = (F + Ff + dp * Ar) / (Ah - Ar)
    assert p_h < 0.9 * s.regen_cutoff  # the regeneration is open
    Q, Qg = (Ah - rho * Ar) * vel, rho * Ar * vel
    tau = np.tile([0, 0, F, 0], (5, 1)).astype(float)
    v = np.tile([0, 0, vel, 0], (5, 1)).astype(float)
    st = circuit_state(shipped, tau[:1], v[:1])
    # the smooth gate is within 0.2 % of open here (its tail moves the pressures by up to 0.4 %)
    assert st.p_head[0, 1] == pytest.approx(p_h, rel=5e-3)
    assert st.p_rod[0, 1] == pytest.approx(p_h + dp, rel=5e-3)
    assert st.pump_flow[0].sum() == pytest.approx(Q, rel=2e-3)  # the other functions' smoothed flows at rest
    assert st.pump_pressure[0] == pytest.approx([p_h + s.ls_margin] * 2, abs=0.12e6)
    assert st.hydraulic_power[0] == pytest.approx((p_h + s.ls_margin) * Q, rel=0.02)
    r = motion_energy(shipped, np.linspace(0.0, T, 5), tau, v)
    assert r.closure < 1e-6
    assert r.hydraulic == pytest.approx((p_h + s.ls_margin) * Q * T, rel=0.02)
    # the gate's tail (1 - gamma ~ 2e-3) times p_h - p_b takes up to 3 % off the rod-over-head drop dp
    assert r.regeneration_path == pytest.approx(dp * Qg * T, rel=0.04)
    assert r.meter_out == pytest.approx((p_h + dp) * (Ar * vel - Qg) * T, rel=5e-3)
    assert r.work == pytest.approx(F * vel * T, rel=1e-9)
    for k in ("friction", "compensators", "meter_out", "regeneration_path"):
        assert getattr(r, k) >= 0, k


def test_regeneration_boom_lower_and_meter_out_holding(clean):
    """Boom lowering under its weight: the meter-out holds it (p_r at 0, p_h = F / A_h), the rod side regenerates."""
    s = circuit_spec(clean)
    boom = clean.cylinders[0]
    rho = s.regeneration["boom_lower"]
    F, v = 250e3, -0.2
    st = circuit_state(clean, np.array([[0, F, 0, 0]]), np.array([[0, v, 0, 0]]))
    assert st.p_rod[0, 0] == pytest.approx(0.0, abs=P_TOL)
    assert st.p_head[0, 0] == pytest.approx(F / boom.head_area, abs=P_TOL)
    # the smooth gate is 15 widths open at this load: within 0.2 %
    assert st.function_flow[0, 1] == pytest.approx((1 - rho) * boom.rod_area * 0.2, rel=3e-3)
    assert st.tank_flow[0, 1] == pytest.approx((boom.head_area - rho * boom.rod_area) * 0.2, rel=3e-3)


def test_back_pressure_and_friction(shipped):
    """Extension with the meter-out loss and Stribeck friction, by hand."""
    s = circuit_spec(shipped)
    c = shipped.cylinders[2]
    F, v = 50e3, 0.2
    st = circuit_state(shipped, np.array([[0, 0, 0, F]]), np.array([[0, 0, 0, v]]))
    Ff = s.coulomb[2] * math.tanh(v / (0.5 * s.stribeck_velocity)) + s.viscous[2] * v
    assert st.friction[0, 3] == pytest.approx(Ff, rel=1e-9)
    p_r = s.return_pressure + s.meter_out_k * (c.rod_area * v) ** 2
    # the smooth pressure floor's tail, P_EPS^2 / (4 p_h) on the head, A_h / A_r times that on the rod side
    tail = 0.1e6**2 / (4 * (F + Ff) / c.head_area)
    assert st.p_rod[0, 2] == pytest.approx(p_r, abs=1.1 * tail * c.head_area / c.rod_area)
    assert st.p_head[0, 2] == pytest.approx((F + Ff + p_r * c.rod_area) / c.head_area, abs=2.2 * tail)


def test_cushion_raises_the_outlet_pressure(shipped):
    s = circuit_spec(shipped)
    c = shipped.cylinders[2]
    tau, v = np.array([[0, 0, 0, 20e3]] * 2), np.array([[0, 0, 0, 0.3]] * 2)
    qa = np.array([[0, 0.5, 0.5, 0.5 * c.stroke], [0, 0.5, 0.5, c.stroke]])
    st = circuit_state(shipped, tau, v, qa=qa)
    free = s.return_pressure + s.meter_out_k * (c.rod_area * 0.3) ** 2
    assert st.p_rod[0, 2] == pytest.approx(free, abs=5e3)  # + the smooth floor's tail
    # at the stroke end the cushion step (centre half a zone before it, width a quarter) is at 0.947
    c_end = 0.5 * (1 + 0.5 / math.sqrt(0.5**2 + 0.25**2))
    cushioned = s.return_pressure + (free - s.return_pressure) * (1 + s.cushion_factor * c_end)
    assert st.p_rod[1, 2] == pytest.approx(cushioned, abs=5e3)


def test_reliefs(clean):
    """Moving against 95 % of the main relief fails the main-relief row (the LS margin); holding passes the port."""
    s = circuit_spec(clean)
    c = clean.cylinders[0]
    F = 0.95 * s.main_relief * c.head_area
    moving = _one(clean, [0, F, 0, 0], [0, 0.05, 0, 0])
    assert _row(moving, "boom inlet + LS margin (main relief)")[0] > 1
    assert _row(moving, "boom head (port relief)")[0] < 1
    holding = _one(clean, [0, 1.05 * s.main_relief * c.head_area, 0, 0], [0, 0, 0, 0])
    assert _row(holding, "boom head (port relief)")[0] == pytest.approx(1.05 / 1.1, rel=1e-3)
    Vr = clean.swing.volume_per_radian
    sw = _one(clean, [0.9 * s.swing_relief * Vr, 0, 0, 0], [0.3, 0, 0, 0])
    assert _row(sw, "swing high port (swing relief)")[0] == pytest.approx(0.9, abs=0.01)


def test_share_flows_proportional():
    d = np.array([[3e-3, 2e-3, 1e-3], [1e-3, 1e-3, 0.0]])
    out = share_flows(d, np.array([4e-3, 4e-3]))
    assert out[0] == pytest.approx(d[0] * 4 / 6)
    assert out[0].sum() == pytest.approx(4e-3)
    assert out[1] == pytest.approx(d[1])
    # moved to excavator_pin.flowsharing, still importable from the circuit
    from excavator_pin import flowsharing

    assert share_flows is flowsharing.share_flows


def test_circuit_sharing_of_the_shipped_demand(shipped):
    """The circuit's own flows at a saturating demand: swing + boom raise + arm in on the shipped machine's
    confluence, heavy mode, by hand (the swing on pump 2 first, then the two others in proportion)."""
    from excavator_pin.circuitspec import FUNCTIONS
    from excavator_pin.flowsharing import circuit_flows

    s = circuit_spec(shipped)
    q = s.pump_flow_max("heavy")
    d = np.zeros(len(FUNCTIONS))
    d[[FUNCTIONS.index("swing"), FUNCTIONS.index("boom_raise"), FUNCTIONS.index("arm_in")]] = [0.5 * q, q, q]
    out = circuit_flows(s, d, "heavy")
    assert out[FUNCTIONS.index("swing")] == pytest.approx(0.5 * q)
    assert out[FUNCTIONS.index("boom_raise")] == pytest.approx(0.75 * q)
    assert out[FUNCTIONS.index("arm_in")] == pytest.approx(0.75 * q)
    assert out.sum() == pytest.approx(2 * q)


def test_modes_scale_flow_and_torque(shipped):
    s = circuit_spec(shipped)
    assert s.pump_flow_max("economy") / s.pump_flow_max("power") == pytest.approx(1900 / 2100, rel=1e-3)
    assert s.hydraulic_power_limit("economy") < s.hydraulic_power_limit("heavy") < s.hydraulic_power_limit("power")
    with pytest.raises(ModelError, match="work mode"):
        s.pump_flow_max("eco")


# ---------------------------------------------------------------------------- gradients
def _samples(model, n=12, seed=3):
    rng = np.random.default_rng(seed)
    tau = rng.normal(size=(n, 4)) * np.array([4e4, 3e5, 1.5e5, 8e4])
    v = rng.normal(size=(n, 4)) * np.array([0.4, 0.15, 0.2, 0.2])
    S = np.array([c.stroke for c in model.cylinders])
    qa = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(0, 1, (n, 3)) * S])
    qa[:4, 1:] = np.array([0.02, 0.98, 0.03]) * S  # some samples in the cushion zones
    return tau, v, qa


@pytest.mark.parametrize("which", ["shipped", "clean", "defaults"])
def test_gradients_match_finite_differences(which, shipped, clean, tmp_path):
    model = {"shipped": shipped, "clean": clean}.get(which) or _variant(tmp_path, {})
    tau, v, qa = _samples(model)
    out = circuit_constraints(model, tau, v, qa=qa, table1=False)
    scales = {"tau": np.array([4e4, 3e5, 1.5e5, 8e4]), "v": np.array([0.4, 0.15, 0.2, 0.2]), "q": np.ones(4)}
    for key, grad in (("tau", out.d_dtau), ("v", out.d_dqa_dot), ("q", out.d_dqa)):
        for a in range(4):
            h = 1e-6 * scales[key][a]
            args = {"tau": tau.copy(), "v": v.copy(), "q": qa.copy()}
            args[key][:, a] += h
            rp = circuit_constraints(model, args["tau"], args["v"], qa=args["q"], table1=False).ratios
            args[key][:, a] -= 2 * h
            rm = circuit_constraints(model, args["tau"], args["v"], qa=args["q"], table1=False).ratios
            fd = (rp - rm) / (2 * h)
            err = np.abs(fd - grad[:, :, a])
            # truncation (relative) and round-off (eps |ratio| / h)
            tol = 2e-5 * (np.abs(grad[:, :, a]) + np.abs(grad[:, :, a]).max(axis=0, keepdims=True))
            tol = tol + 1e-13 * (np.abs(out.ratios) + 1) / h
            bad = np.argwhere(err > tol)
            assert bad.size == 0, (
                f"{key}[{a}] row {out.names[bad[0][1]]}: fd {fd[tuple(bad[0])]} vs {grad[:, :, a][tuple(bad[0])]}"
            )


def test_table1_gradients_and_leading_shape(shipped):
    tau, v, _ = _samples(shipped)
    out = table1_constraints(shipped, tau, v)
    for a in range(4):
        h = 1e-3
        e = np.zeros(4)
        e[a] = h
        fd_t = (table1_constraints(shipped, tau + e * 1e5, v).ratios - out.ratios) / (h * 1e5)
        fd_v = (table1_constraints(shipped, tau, v + e).ratios - table1_constraints(shipped, tau, v - e).ratios) / (
            2 * h
        )
        assert np.allclose(fd_t, out.d_dtau[:, :, a], rtol=1e-6, atol=1e-9)
        assert np.allclose(fd_v, out.d_dqa_dot[:, :, a], rtol=1e-6, atol=1e-9)
    batched = circuit_constraints(shipped, tau.reshape(3, 4, 4), v.reshape(3, 4, 4), table1=False)
    assert batched.ratios.shape[0] == 12


# ---------------------------------------------------------------------------- table1 = today's idealisation
def test_table1_equals_hydraulics_idealisation(shipped):
    tau, v, _ = _samples(shipped, n=20)
    out = table1_constraints(shipped, tau, v)
    h, sw = shipped.hydraulics, shipped.swing
    r = {k: out.ratios[:, [i for i, kind in enumerate(out.kinds) if kind == k]] for k in set(out.kinds)}
    p_head, p_rod = cylinder_pressures(shipped, tau[:, 1:])
    pr = r["pressure"]
    assert np.allclose(np.maximum(pr[:, :3], 0) * h.relief_pressure, p_head)
    assert np.allclose(np.maximum(pr[:, 3:6], 0) * h.relief_pressure, p_rod)
    assert np.allclose(np.maximum(pr[:, 6], pr[:, 7]) * sw.max_torque, np.abs(tau[:, 0]))
    share = np.array([sw.max_flow, *(c.max_flow for c in shipped.cylinders)])
    fl = r["flow"]
    assert np.allclose(np.maximum(fl[:, :4], fl[:, 4:]) * share, pump_flows(shipped, v))
    assert np.allclose(r["total_flow"].max(axis=1) * h.max_total_flow, pump_flows(shipped, v).sum(axis=1))
    assert np.allclose(np.maximum(r["power"].max(axis=1), 0) * h.power_limit, total_power(tau, v))
    assert np.allclose(r["swing_speed"].max(axis=1) * sw.max_speed, np.abs(v[:, 0]))


def test_table1_equals_the_planner_client(shipped):
    """The rows of the planner's ExcavatorPhaseClient today, value and derivative, for the same tau and rates."""
    kw = {"hydraulics": "table1"} if "hydraulics" in inspect.signature(ExcavatorPhaseClient).parameters else {}
    client = ExcavatorPhaseClient(shipped, "lift", payload=1500.0, **kw)
    rng = np.random.default_rng(5)
    M = 6
    q = np.tile(shipped.qa_mid, (M, 1)) + rng.normal(size=(M, 4)) * np.array([0.3, 0.1, 0.1, 0.1])
    v = rng.normal(size=(M, 4)) * 0.2
    a = rng.normal(size=(M, 4)) * 0.2
    ev = client.evaluate(q, v, a, derivatives=True)
    cons = {c.name: c for c in ev.constraints}
    out = table1_constraints(shipped, ev.tau, v)
    for kind in ("pressure", "flow", "total_flow", "power", "swing_speed"):
        cols = [i for i, k in enumerate(out.kinds) if k == kind]
        c = cons[kind]
        assert np.allclose(out.ratios[:, cols], c.ratio, rtol=1e-12, atol=1e-12), kind
        if c.d_tau is not None:
            assert np.allclose(out.d_dtau[:, cols], c.d_tau, rtol=1e-12, atol=1e-15), kind
        if c.d_v is not None:
            assert np.allclose(out.d_dqa_dot[:, cols], c.d_v, rtol=1e-12, atol=1e-15), kind


# ---------------------------------------------------------------------------- value-only path, one evaluation
@pytest.mark.parametrize("with_q", [True, False])
def test_value_only_path_gives_the_same_values(shipped, with_q):
    """derivatives=False computes the same ratios (bitwise: the same operations on the values), no gradients;
    circuit_evaluation's rows and state are circuit_constraints' and circuit_state's."""
    from excavator_pin.circuit import circuit_evaluation

    tau, v, qa = _samples(shipped, n=40, seed=11)
    v[::5] = 0.0  # at rest: the blends at one half
    q = qa if with_q else None
    full = circuit_constraints(shipped, tau, v, "heavy", qa=q, table1=False)
    fast = circuit_constraints(shipped, tau, v, "heavy", qa=q, table1=False, derivatives=False)
    assert fast.names == full.names and fast.kinds == full.kinds
    np.testing.assert_array_equal(fast.ratios, full.ratios)
    assert fast.d_dtau is None and fast.d_dqa_dot is None and fast.d_dqa is None
    cc, st = circuit_evaluation(shipped, tau, v, "heavy", qa=q)
    np.testing.assert_array_equal(cc.ratios, full.ratios)
    np.testing.assert_array_equal(cc.d_dtau, full.d_dtau)
    ref = circuit_state(shipped, tau, v, "heavy", q)
    for name in ("p_head", "p_rod", "pump_pressure", "pump_flow", "function_flow", "hydraulic_power", "ratios"):
        np.testing.assert_array_equal(getattr(st, name), getattr(ref, name), err_msg=name)


def test_vectorised_cylinders_are_independent(shipped):
    """Each cylinder's rows depend on its own effort, rate and stroke only: changing the arm's input moves no
    boom or bucket pressure row, and a sample's rows do not depend on the other samples in the call."""
    tau, v, qa = _samples(shipped, n=8, seed=2)
    out = circuit_constraints(shipped, tau, v, qa=qa, table1=False)
    tau2 = tau.copy()
    tau2[:, 2] *= 1.7
    out2 = circuit_constraints(shipped, tau2, v, qa=qa, table1=False)
    for name in ("boom head (port relief)", "bucket rod (port relief)", "boom inlet + LS margin (main relief)"):
        np.testing.assert_array_equal(_row(out, name), _row(out2, name))
    assert not np.allclose(_row(out, "arm head (port relief)"), _row(out2, "arm head (port relief)"))
    one = circuit_constraints(shipped, tau[3:4], v[3:4], qa=qa[3:4], table1=False)
    np.testing.assert_allclose(one.ratios[0], out.ratios[3], rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(one.d_dqa_dot[0], out.d_dqa_dot[3], rtol=1e-14, atol=1e-15)


def test_function_of_is_public():
    import excavator_pin.circuit as circuit

    assert "function_of" in circuit.__all__
    assert circuit.function_of(1, 0.1) == "boom_raise" and circuit.function_of(2, -0.1) == "arm_out"
    assert circuit.function_of(0, -1.0) == "swing"


def test_the_client_reports_the_circuits_pressures(shipped):
    """With the circuit, the client's extra pressures, flows and power are circuit_state's (chamber pressures
    with back-pressure, pump flows and pressures), and its value-only rows equal those with derivatives;
    with Table 1 they stay hydraulics.py's."""
    from excavator_pin.circuit import actuator_flows

    rng = np.random.default_rng(8)
    M = 7
    q = np.tile(shipped.qa_mid, (M, 1)) + rng.normal(size=(M, 4)) * np.array([0.3, 0.1, 0.1, 0.1])
    v = rng.normal(size=(M, 4)) * 0.2
    a = rng.normal(size=(M, 4)) * 0.2
    client = ExcavatorPhaseClient(shipped, "lift", payload=1500.0, hydraulics="circuit", work_mode="economy")
    ev = client.evaluate(q, v, a, derivatives=True)
    fast = client.evaluate(q, v, a, derivatives=False)
    st = circuit_state(shipped, ev.tau, v, "economy", q)
    np.testing.assert_array_equal(ev.extra["p_head"], st.p_head)
    np.testing.assert_array_equal(ev.extra["p_rod"], st.p_rod)
    np.testing.assert_array_equal(ev.extra["pump_pressure"], st.pump_pressure)
    np.testing.assert_array_equal(ev.extra["flow"], actuator_flows(st))
    np.testing.assert_array_equal(ev.extra["power_total"], st.hydraulic_power)
    assert np.all(st.p_rod[np.abs(v[:, 1:]) > 0.01] > 0)  # back-pressure: never the Table-1 0 Pa
    np.testing.assert_allclose(actuator_flows(st).sum(axis=1), st.pump_flow.sum(axis=1), rtol=1e-12)
    # the value-only dynamics rounds tau differently (1e-16 relative): the rows on its own tau are the same bits
    ref = circuit_constraints(shipped, fast.tau, v, "economy", qa=q, table1=False)
    kinds = np.asarray(ref.kinds)
    for c, f in zip(ev.constraints, fast.constraints, strict=True):
        assert c.name == f.name
        np.testing.assert_allclose(c.ratio, f.ratio, rtol=1e-12, atol=1e-12)
        if f.name in ("pressure", "flow", "pump_torque"):
            kind = {"pump_torque": "torque"}.get(f.name, f.name)
            np.testing.assert_array_equal(f.ratio, ref.ratios[:, kinds == kind])
            assert f.d_tau is None and f.d_v is None
    t1 = ExcavatorPhaseClient(shipped, "lift", payload=1500.0, hydraulics="table1").evaluate(q, v, a, False)
    p_head, p_rod = cylinder_pressures(shipped, t1.tau[:, 1:])
    np.testing.assert_array_equal(t1.extra["p_head"], p_head)
    np.testing.assert_array_equal(t1.extra["p_rod"], p_rod)
    assert "pump_pressure" not in t1.extra


# ---------------------------------------------------------------------------- the compiled kernel
@pytest.mark.parametrize(("which", "with_q", "mode"), [("shipped", True, "power"), ("clean", False, "economy")])
def test_kernel_matches_the_numpy_reference(shipped, clean, which, with_q, mode):
    """The compiled kernel (kernels/circuit.py) against the numpy Dual reference, rows, derivatives and state,
    to round-off (numpy's vectorised exp / tanh and the C library's differ in the last bit)."""
    from excavator_pin.circuit import _reference_evaluation, circuit_evaluation

    model = {"shipped": shipped, "clean": clean}[which]
    tau, v, qa = _samples(model, n=60, seed=21)
    v[::6] = 0.0
    v[1::7] *= 1e-3  # inside the smoothing widths
    tau[2::9] *= -1.0
    q = qa if with_q else None
    for derivatives in (True, False):
        a, sa = circuit_evaluation(model, tau, v, mode, q, derivatives=derivatives)
        b, sb = _reference_evaluation(model, tau, v, mode, q, derivatives=derivatives)
        assert a.names == b.names and a.kinds == b.kinds
        fields = ("ratios", "d_dtau", "d_dqa_dot", "d_dqa") if derivatives else ("ratios",)
        for f in fields:
            x, y = getattr(a, f), getattr(b, f)
            scale = np.abs(y).max(axis=0, keepdims=True)
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-14 * scale.max(), err_msg=f)
            assert np.all(np.abs(x - y) <= 1e-13 * scale), f  # per row: to its own largest value
        if not derivatives:
            assert a.d_dtau is None and b.d_dtau is None
        for f in (
            "p_head",
            "p_rod",
            "p_inlet",
            "function_flow",
            "regen_flow",
            "tank_flow",
            "inlet_pressure",
            "outlet_pressure",
            "pump_pressure",
            "pump_flow",
            "hydraulic_power",
            "friction",
            "swing_high",
        ):
            x, y = getattr(sa, f), getattr(sb, f)
            np.testing.assert_allclose(x, y, rtol=1e-13, atol=1e-13 * np.abs(y).max() + 1e-300, err_msg=f)


def test_kernel_leading_shape_and_layout(shipped):
    """Leading dimensions and non-contiguous inputs (a transposed view) give the flat call's rows."""
    tau, v, qa = _samples(shipped, n=12, seed=4)
    flat = circuit_constraints(shipped, tau, v, qa=qa, table1=False)
    out = circuit_constraints(
        shipped, tau.reshape(3, 4, 4), np.asfortranarray(v).reshape(3, 4, 4), qa=qa.reshape(3, 4, 4), table1=False
    )
    np.testing.assert_array_equal(out.ratios, flat.ratios)
    st = circuit_state(shipped, tau.reshape(3, 4, 4), v.T.copy().T.reshape(3, 4, 4), "power", qa.reshape(3, 4, 4))
    assert st.p_head.shape == (3, 4, 3) and st.pump_flow.shape == (3, 4, circuit_spec(shipped).pump_count)
    np.testing.assert_array_equal(st.ratios.reshape(12, -1), flat.ratios)


def test_lazy_state_is_the_eager_state_bit_for_bit(shipped):
    """circuit_evaluation_lazy: the same rows as circuit_evaluation and, on demand, the same state record
    (built once); the planner client's extra builds it only when read, with the same numbers."""
    import pickle

    from excavator_pin.circuit import actuator_flows, circuit_evaluation, circuit_evaluation_lazy
    from excavator_pin.constraints import ExcavatorPhaseClient

    rng = np.random.default_rng(21)
    M = 9
    q = np.tile(shipped.qa_mid, (M, 1)) + rng.normal(size=(M, 4)) * np.array([0.3, 0.1, 0.1, 0.1])
    v = rng.normal(size=(M, 4)) * 0.2
    tau = rng.normal(size=(M, 4)) * np.array([3e4, 3e5, 2e5, 1e5])
    for deriv in (True, False):
        cc, st = circuit_evaluation(shipped, tau, v, "power", q, derivatives=deriv)
        lc, state = circuit_evaluation_lazy(shipped, tau, v, "power", q, derivatives=deriv)
        for a, b in zip(cc[:4], lc[:4]):
            assert (a is None and b is None) or np.array_equal(a, b)
        first = state()
        assert state() is first
        for f in st.__dataclass_fields__:
            assert np.array_equal(getattr(st, f), getattr(first, f))
    client = ExcavatorPhaseClient(shipped, "lift", payload=1500.0, hydraulics="circuit")
    a = rng.normal(size=(M, 4)) * 0.2
    ev = client.evaluate(q, v, a, derivatives=True)
    assert "p_head" not in dict.keys(ev.extra)  # not built by the evaluation
    assert "p_head" in ev.extra and "pump_flow" in ev.extra and "nothing" not in ev.extra
    st = circuit_evaluation(shipped, ev.tau, v, client.work_mode, q, derivatives=False)[1]
    np.testing.assert_array_equal(ev.extra.get("pump_pressure"), st.pump_pressure)
    assert "p_head" in dict.keys(ev.extra)  # built once, on the first read, all entries at once
    np.testing.assert_array_equal(ev.extra["flow"], actuator_flows(st))
    ev2 = client.evaluate(q, v, a, derivatives=True)
    plain = pickle.loads(pickle.dumps(ev2.extra))  # a plain dict with every entry
    assert type(plain) is dict and set(plain) == set(ev.extra) and len(ev2.extra) == len(plain)
    np.testing.assert_array_equal(plain["p_rod"], st.p_rod)
    assert {**client.evaluate(q, v, a, False).extra}.keys() == plain.keys()
