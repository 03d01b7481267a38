"""Steady-state (quasi-static) hydraulic circuit of a 20-40 t excavator, with exact derivatives.

Planner-side entry point::

    out = circuit_constraints(model, tau_a, qa_dot, mode="power", qa=None)
    out.ratios      # (M, K) constraint ratios, feasible when <= 1
    out.d_dtau      # (M, K, 4) d ratio / d tau_a   (N m, N)^-1
    out.d_dqa_dot   # (M, K, 4) d ratio / d qa_dot  (rad/s, m/s)^-1
    out.d_dqa       # (M, K, 4) d ratio / d qa (cushioning; zeros when qa is None)
    out.names       # K row names;  out.kinds: K of "pressure" / "flow" / "torque" (table1: its groups)

``tau_a`` (..., 4) are the efforts the actuators apply to the mechanism (swing torque N m, boom, arm, bucket
cylinder forces N, positive pushing) and ``qa_dot`` (..., 4) the rates (rad/s, m/s), as the planner's
dynamics gives them; leading dimensions are flattened to M samples. ``mode`` is a work mode of
:data:`~excavator_pin.circuitspec.MODES`. With ``[hydraulics] model = "table1"`` (or ``table1=True``) the
rows are the paper's Table-1 constraints exactly as :mod:`excavator_pin.constraints` writes them today
(:func:`table1_constraints`); otherwise the circuit model's rows below. The derivatives are exact
derivatives of the (smoothed) model, computed in forward mode (:mod:`excavator_pin._dual`).

The model, per sample (parameters: :mod:`excavator_pin.circuitspec`):

* **Friction.** The hydraulic force of cylinder i is ``F_h = F + F_f(v)``,
  ``F_f = (F_c + (F_s - F_c) exp(-(v / v_s)^2)) tanh(v / v_t) + b v`` (Stribeck, ``F_s`` = breakaway =
  ``stribeck_ratio F_c``, ``v_t = v_s / 2``: smooth, so there is no stiction at v = 0 exactly); the swing
  motor's torque ``tau_h = tau + T_c tanh(omega / 0.02) + b omega``.
* **Chamber pressures.** Extending (v > 0): the rod side returns to tank through the meter-out spool and the
  return line, ``p_r = p_ret + k (1 + k_c c(s)) (A_r v)^2`` (return-line back-pressure, ``k`` from
  ``meter_out_loss``; ``c(s)`` the end-of-stroke cushion, 0 .. 1 over the last ``cushion_length`` of the
  stroke, only when ``qa`` is given), and ``p_h = (F_h + p_r A_r) / A_h``; an overrunning load (``p_h`` would
  be < 0) is held by the meter-out: ``p_h = 0`` and ``p_r = -F_h / A_r`` (smooth max, below). Retracting:
  mirrored (``p_h`` = back-pressure of the head flow, ``p_r = (p_h A_h - F_h) / A_r`` floored at 0, e.g. the
  boom lowering on its meter-out). The two directions are blended by a smooth step of v (width about 5 mm/s).
* **Regeneration** (``arm_in``, ``boom_lower``): a share ``rho`` of the rod-side flow goes back to the inlet.
  Arm in: open while the head pressure without it stays below ``regen_cutoff`` (smooth gate of width 5 % of
  it, ``gamma`` in [0, 1]); open, the rod side sits ``regen_loss`` above the head (its oil passes into the head;
  the valve throttles the rest's return to tank), ``p_r = (1 - gamma) p_b + gamma (p_h + dp)``, so ``p_h = (F_h +
  ((1 - gamma) p_b + gamma dp) A_r) / (A_h - gamma A_r)``, and the pump supplies ``(A_h - g A_r) v`` with ``g =
  rho gamma`` (the forward simulator's valve gives the same pressures within 0.2 %, ``tests/test_valves.py``).
  Boom lower: open while the head pressure exceeds the rod's (the boom's weight overruns), the pump supplies
  ``(1 - g) A_r |v|``.
* **Pumps and load sensing.** Each function draws its pump flow from the pumps of ``pumps`` (confluence). A
  pump's pressure is the highest inlet pressure of the functions it feeds plus ``ls_margin`` (the pump at
  ``ls_margin`` when none moves): a smooth maximum (log-sum-exp, scale 0.1 MPa: at most 0.1 MPa x log(n + 1)
  high) of ``a_f (p_in,f + margin)``, with the activity ``a_f = Q_f^2 / (Q_f^2 + q_a^2)``, ``q_a`` = 5 % of a
  pump's flow, so that a function at rest does not set the pump pressure. This is the one smoothing on the
  optimistic side: a function drawing 10 % of a pump's flow (0.4 L/s on the 30 t machine, its boom at 13 mm/s)
  enters with 0.8 of its load pressure, at 25 % with 0.96. The width is a choice for the planner: with
  1 % the pump pressure jumps to a loaded boom's within 20 ms as the boom starts, which the planner's
  re-check grid cannot resolve (the default cycle's dig then fails its re-check by 4 %).
* **Flow feasibility** (exact): the demands can be routed to the pumps iff, for every set S of pumps, the
  functions fed only by pumps in S draw at most ``|S| Q_max`` (Hall's theorem); ``Q_max`` = displacement x
  mode speed x eta_v. Plus each function's ``spool_flow``.
* **Torque (P-Q hyperbola).** Total horsepower control: both pumps take the same displacement, limited so that
  the shared input torque ``q (p_1 + p_2) / (2 pi eta_hm) <= T_lim`` at the mode's speed, i.e.
  ``Q_j (p_1 + p_2) <= W = eta_v eta_hm T_lim omega`` for each pump j. With the demands routed to balance the
  pumps, the largest pump flow is ``max_S d_S / |S|`` (exact for two pumps), which gives one row per set S.
* **Reliefs.** Main relief on the load-sensing signal (inlet pressure + margin <= main relief, per
  cylinder); port (overload) reliefs on both chambers of each cylinder, holding too; swing relief on the
  swing motor's high port (back-pressure + ``|tau_h| / V``). The pump feeds the swing at its high port while
  the motor drives (``tau_h omega > 0``), at the back-pressure while it brakes (the brake valve holds it).
* **Flow sharing at saturation.** The planner keeps the demand within the supply, so sharing never acts in a
  feasible plan; when it must (the forward simulation, an over-demanding input) the machine's ``[circuit]
  sharing`` decides: ``"priority"`` (the default: swing, then boom raise served first) or
  ``"proportional"`` (post-compensated, anti-saturation: every function slows alike,
  :func:`share_flows`); :mod:`excavator_pin.flowsharing` (re-exported here: :func:`share_flows`).

Smoothing errors (the model's only approximations of the corners; conservative or < 1 % but for the LS
activity above): smooth
``max(v, 0)`` at most 0.05 mm/s high at v = 0 (flows 0.05 mm/s x area high: 1.5 cm^3/s for the boom);
pressure floors at most 0.05 MPa high; the pump-pressure maximum at most 0.1 MPa x log(n + 1) high; smooth
``|omega|`` at most 1e-4 rad/s high; ``|dp|`` at most 0.1 MPa high; the direction blend switches over
about 5 mm/s (the pressures of the two directions differ only where the load changes side); the
regeneration gates are smooth steps (within 0.2 % of open / closed 15 widths from their threshold). At
v = 0 exactly the blend weighs both directions by one half, so a sample at rest checks the main relief on
about half the holding pressure (the port reliefs check it fully). The smooth pressure floor's tail adds
``P_EPS^2 / (4 p)`` to a pressure p (640 Pa at 4 MPa), ``A_h / A_r`` times that on the other chamber.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from .circuitref import (
    _EXT,
    _RET,
    LSE_SCALE,
    P_EPS,
    Q_EPS,
    V_EPS,
    W_DIR,
    W_EPS,
    _evaluate,
    _row_layout,
    _rows,
    _subsets,
)
from .circuitspec import FUNCTIONS, CircuitSpec, circuit_spec
from .circuitstate import CircuitState, actuator_flows, build_state, kernel_values
from .errors import ExcavatorPinError
from .flowsharing import share_flows
from .specs import ExcavatorModel

__all__ = [
    "CircuitConstraints",
    "CircuitState",
    "actuator_flows",
    "circuit_constraints",
    "circuit_evaluation",
    "circuit_evaluation_lazy",
    "circuit_state",
    "function_of",
    "share_flows",
    "table1_constraints",
]


class CircuitConstraints(NamedTuple):
    """The constraint rows of one call (see the module docstring)."""

    ratios: np.ndarray
    d_dtau: np.ndarray
    d_dqa_dot: np.ndarray
    d_dqa: np.ndarray
    names: list[str]
    kinds: list[str]


def _inputs(model: ExcavatorModel, tau_a, qa_dot, qa):
    tau = np.asarray(tau_a, dtype=float)
    v = np.asarray(qa_dot, dtype=float)
    if tau.shape[-1:] != (4,) or v.shape != tau.shape:
        raise ExcavatorPinError(
            f"circuit: tau_a and qa_dot must have the same shape (..., 4), got {tau.shape} and {v.shape}"
        )
    lead = tau.shape[:-1]
    q = None
    if qa is not None:
        q = np.asarray(qa, dtype=float)
        if q.shape != tau.shape:
            raise ExcavatorPinError(f"circuit: qa must have the shape of tau_a {tau.shape}, got {q.shape}")
        q = q.reshape(-1, 4)
    tau, v = tau.reshape(-1, 4), v.reshape(-1, 4)
    for name, x in (("tau_a", tau), ("qa_dot", v), ("qa", q)):
        if x is not None and not np.isfinite(x).all():
            raise ExcavatorPinError(f"circuit: {name} has a non-finite entry")
    return lead, tau, v, q


def circuit_constraints(
    model: ExcavatorModel,
    tau_a: np.ndarray,
    qa_dot: np.ndarray,
    mode: str = "power",
    qa: np.ndarray | None = None,
    *,
    table1: bool | None = None,
    derivatives: bool = True,
) -> CircuitConstraints:
    """The planner's hydraulic constraint rows with their exact derivatives (see the module docstring).

    Args:
        model: the excavator.
        tau_a: (..., 4) actuator efforts (N m, N).
        qa_dot: (..., 4) actuator rates (rad/s, m/s).
        mode: work mode, ``"power"``, ``"heavy"`` or ``"economy"`` (table1: ignored).
        qa: (..., 4) actuator positions (rad, m) for the end-of-stroke cushioning; None = no cushion.
        table1: True = the Table-1 rows, False = the circuit's; None = the model's ``[hydraulics] model``.
        derivatives: False = the ratios only (the same values, ``d_dtau``, ``d_dqa_dot`` and ``d_dqa``
            None), for the evaluations that need no gradient (re-checks, line-search probes).

    Returns:
        :class:`CircuitConstraints` with M = the product of the leading dimensions.
    """
    spec = circuit_spec(model)
    if table1 is None:
        table1 = spec.model == "table1"
    if table1:
        out = table1_constraints(model, tau_a, qa_dot)
        return out if derivatives else out._replace(d_dtau=None, d_dqa_dot=None, d_dqa=None)
    return circuit_evaluation(model, tau_a, qa_dot, mode, qa, derivatives=derivatives)[0]


def table1_constraints(model: ExcavatorModel, tau_a: np.ndarray, qa_dot: np.ndarray) -> CircuitConstraints:
    """The paper's Table-1 rows at the machine's limits, as :mod:`excavator_pin.constraints` writes them.

    Groups (``kinds``): ``pressure`` (head and rod pressure of each cylinder over the relief, the unloaded
    side at 0 Pa; swing torque +-), ``flow`` (each actuator's flow share, both directions), ``total_flow``
    (the 16 sign combinations of ``sum |A v| <= Q_max``), ``power`` (the 15 non-empty subsets of
    ``sum max(tau v, 0) <= W_max``), ``swing_speed`` (+-). Piecewise linear: the derivatives are exact.
    """
    _, tau, v, _ = _inputs(model, tau_a, qa_dot, None)
    M = tau.shape[0]
    h, sw = model.hydraulics, model.swing
    head = np.array([c.head_area for c in model.cylinders])
    rod = np.array([c.rod_area for c in model.cylinders])
    P = h.relief_pressure
    rows_t, rows_v, names, kinds = [], [], [], []

    def add(name, kind, ct=None, cv=None, const=None):
        rows_t.append(np.zeros(4) if ct is None else ct)
        rows_v.append(np.zeros(4) if cv is None else cv)
        names.append(name)
        kinds.append(kind)

    e = np.eye(4)
    for i, c in enumerate(model.cylinders):
        add(f"{c.name} head pressure", "pressure", ct=e[i + 1] / (P * head[i]))
    for i, c in enumerate(model.cylinders):
        add(f"{c.name} rod pressure", "pressure", ct=-e[i + 1] / (P * rod[i]))
    add("swing torque +", "pressure", ct=e[0] / sw.max_torque)
    add("swing torque -", "pressure", ct=-e[0] / sw.max_torque)
    share = np.array([sw.max_flow, *(c.max_flow for c in model.cylinders)])
    up = np.concatenate([[sw.volume_per_radian], head])
    down = np.concatenate([[sw.volume_per_radian], rod])
    labels = ["swing", *(c.name for c in model.cylinders)]
    for i in range(4):
        add(f"{labels[i]} flow +", "flow", cv=e[i] * up[i] / share[i])
    for i in range(4):
        add(f"{labels[i]} flow -", "flow", cv=-e[i] * down[i] / share[i])
    for signs in itertools.product((0, 1), repeat=4):
        add("pump flow", "total_flow", cv=np.where(np.array(signs) == 0, up, -down) / h.max_total_flow)
    linear_t = np.array(rows_t)  # (K1, 4)
    linear_v = np.array(rows_v)
    ratios_lin = tau @ linear_t.T + v @ linear_v.T
    dt = np.broadcast_to(linear_t, (M, *linear_t.shape)).copy()
    dv = np.broadcast_to(linear_v, (M, *linear_v.shape)).copy()
    subsets = np.array([s for s in itertools.product((0, 1), repeat=4) if any(s)], dtype=float)
    pw = tau * v
    r_pow = pw @ subsets.T / h.power_limit
    dt_pow = subsets[None] * v[:, None, :] / h.power_limit
    dv_pow = subsets[None] * tau[:, None, :] / h.power_limit
    r_sw = np.column_stack([v[:, 0], -v[:, 0]]) / sw.max_speed
    dv_sw = np.zeros((M, 2, 4))
    dv_sw[:, 0, 0], dv_sw[:, 1, 0] = 1 / sw.max_speed, -1 / sw.max_speed
    ratios = np.concatenate([ratios_lin, r_pow, r_sw], axis=1)
    d_dtau = np.concatenate([dt, dt_pow, np.zeros((M, 2, 4))], axis=1)
    d_dv = np.concatenate([dv, dv_pow, dv_sw], axis=1)
    names += ["hydraulic power"] * 15 + ["swing +", "swing -"]
    kinds += ["power"] * 15 + ["swing_speed"] * 2
    return CircuitConstraints(ratios, d_dtau, d_dv, np.zeros_like(d_dv), names, kinds)


def circuit_state(
    model: ExcavatorModel,
    tau_a: np.ndarray,
    qa_dot: np.ndarray,
    mode: str = "power",
    qa: np.ndarray | None = None,
) -> CircuitState:
    """The circuit's steady state for efforts and rates (see :class:`CircuitState`; always the circuit model)."""
    return circuit_evaluation(model, tau_a, qa_dot, mode, qa, derivatives=False)[1]


def circuit_evaluation(
    model: ExcavatorModel,
    tau_a: np.ndarray,
    qa_dot: np.ndarray,
    mode: str = "power",
    qa: np.ndarray | None = None,
    *,
    derivatives: bool = True,
) -> tuple[CircuitConstraints, CircuitState]:
    """:func:`circuit_constraints` and :func:`circuit_state` of one evaluation of the circuit (always the
    circuit model): the planner's rows (with derivatives unless ``derivatives`` is False) and the
    pressures, flows and power behind them, at the cost of one.

    Computed by the compiled kernel (:mod:`excavator_pin.kernels.circuit`: one pass per sample; compiled
    or loaded from its cache on the first call of a process); :func:`_reference_evaluation` is the numpy
    reference it is tested against (the same values to round-off).
    """
    cc, state = circuit_evaluation_lazy(model, tau_a, qa_dot, mode, qa, derivatives=derivatives)
    return cc, state()


def _kernel_inputs(model: ExcavatorModel, tau_a, qa_dot, qa, mode: str) -> tuple:
    """What the circuit kernels take: ``(spec, lead, tau, v, q, has_q, packed)``, the spec with the mode
    checked, the leading shape, contiguous (M, 4) efforts, rates and strokes (zeros when ``qa`` is None),
    and :func:`_pack`'s parameters ``(P, feeds, sets, size, names, kinds)``."""
    spec = circuit_spec(model)
    spec.pump_flow_max(mode)  # checks the mode
    lead, tau, v, q = _inputs(model, tau_a, qa_dot, qa)
    qq = np.ascontiguousarray(q) if q is not None else np.zeros_like(tau)
    packed = _pack(model, spec, mode)
    return spec, lead, np.ascontiguousarray(tau), np.ascontiguousarray(v), qq, q is not None, packed


def circuit_evaluation_lazy(
    model: ExcavatorModel,
    tau_a: np.ndarray,
    qa_dot: np.ndarray,
    mode: str = "power",
    qa: np.ndarray | None = None,
    *,
    derivatives: bool = True,
) -> tuple[CircuitConstraints, Callable[[], CircuitState]]:
    """:func:`circuit_evaluation` with the :class:`CircuitState` built only when asked for.

    The planner's evaluations need the rows only; the state record (and the pump flows balanced
    behind it) is built by the returned function on its first call (later calls return the same
    record), from the kernel's outputs of this evaluation: the same numbers as
    :func:`circuit_evaluation`, bit for bit.

    Returns:
        ``(rows, state)``: :class:`CircuitConstraints` and a function of no arguments returning the
        :class:`CircuitState`.
    """
    from .kernels import circuit as kc

    spec, lead, tau, v, qq, has_q, (P, feeds, sets, size, names, kinds) = _kernel_inputs(model, tau_a, qa_dot, qa, mode)
    M, K = tau.shape[0], len(names)
    R = np.empty((M, K))
    G = np.zeros((3, M, K, 4)) if derivatives else _NO_G  # d / d tau_a, qa_dot, qa (contiguous blocks)
    S = np.empty((M, kc.S_PUMP + spec.pump_count))
    kc.get()(
        tau,
        v,
        qq,
        has_q,
        P,
        feeds,
        sets,
        size,
        derivatives,
        R,
        G,
        S,
        _NO_OUTPUT,
        _NO_OUTPUT,
    )
    if derivatives:
        cc = CircuitConstraints(R, G[0], G[1], G[2] if has_q else np.zeros((M, K, 4)), names, kinds)
    else:
        cc = CircuitConstraints(R, None, None, None, names, kinds)
    built: list[CircuitState] = []

    def state() -> CircuitState:
        if not built:
            built.append(build_state(spec, mode, lead, kernel_values(S), R, names))
        return built[0]

    return cc, state


#: the kernel's optional outputs not asked for (0 rows), and no row derivatives
_NO_OUTPUT, _NO_G = np.zeros((0, 0, 0)), np.zeros((0, 0, 0, 0))


def _pack(model: ExcavatorModel, spec: CircuitSpec, mode: str) -> tuple:
    """The kernel's parameters for a model and work mode (cached on the model): P, feeds, sets, set sizes
    (see :mod:`excavator_pin.kernels.circuit`), row names and kinds."""
    cache = model._extra.setdefault("circuit_pack", {})
    hit = cache.get(mode)
    if hit is not None and hit[0] is spec:
        return hit[1]
    from .kernels import circuit as kc

    P = np.zeros(kc.N_PARAMS)
    cyl = model.cylinders

    def put(off, vals):
        P[off : off + len(vals)] = vals

    put(kc.C_AH, [c.head_area for c in cyl])
    put(kc.C_AR, [c.rod_area for c in cyl])
    put(kc.C_STROKE, [c.stroke for c in cyl])
    put(kc.C_FC, spec.coulomb)
    put(kc.C_VISC, spec.viscous)
    put(kc.C_RHO_EXT, [spec.regeneration[f] for f in _EXT])
    put(kc.C_RHO_RET, [spec.regeneration[f] for f in _RET])
    put(kc.C_K, [spec.meter_out_k, spec.cushion_factor, spec.return_pressure, spec.regen_loss])
    put(kc.C_SRATIO, [spec.stribeck_ratio, spec.stribeck_velocity, spec.cushion_length, spec.regen_cutoff])
    put(kc.C_VR, [model.swing.volume_per_radian, spec.swing_coulomb, spec.swing_viscous, spec.eta_motor])
    put(kc.C_QACT, [0.05 * model.hydraulics.pump_flow, spec.ls_margin, spec.main_relief, spec.port_relief])
    put(kc.C_SWREL, [spec.swing_relief, spec.pump_flow_max(mode), spec.hydraulic_power_limit(mode)])
    put(kc.C_SPOOL, [spec.spool_flow[f] for f in FUNCTIONS])
    put(kc.C_EPS, [V_EPS, Q_EPS, W_EPS, W_DIR, P_EPS, LSE_SCALE])
    n = spec.pump_count
    feeds = np.array([[int(j in spec.pumps[f]) for f in FUNCTIONS] for j in range(n)], dtype=np.int64)
    subs = _subsets(n)
    sets = np.array([[int(set(spec.pumps[f]) <= set(S)) for f in FUNCTIONS] for S in subs], dtype=np.int64)
    size = np.array([len(S) for S in subs], dtype=np.int64)
    names, kinds = _row_layout(model, spec)
    out = (P, feeds, sets, size, names, kinds)
    cache[mode] = (spec, out)
    return out


def _reference_evaluation(
    model: ExcavatorModel,
    tau_a: np.ndarray,
    qa_dot: np.ndarray,
    mode: str = "power",
    qa: np.ndarray | None = None,
    *,
    derivatives: bool = True,
) -> tuple[CircuitConstraints, CircuitState]:
    """:func:`circuit_evaluation` by the numpy reference (:func:`_evaluate`, :class:`~excavator_pin._dual.Dual`
    arithmetic vectorised over the samples): what the compiled kernel is tested against."""
    spec = circuit_spec(model)
    spec.pump_flow_max(mode)  # checks the mode
    lead, tau, v, q = _inputs(model, tau_a, qa_dot, qa)
    ev = _evaluate(model, spec, tau, v, q, mode, derivatives)
    rows, names, kinds = _rows(model, spec, ev, mode)
    if derivatives:
        G = rows.g  # (M, K, 12)
        d_dqa = G[:, :, 8:].copy() if q is not None else np.zeros_like(G[:, :, 8:])
        cc = CircuitConstraints(rows.v, G[:, :, :4].copy(), G[:, :, 4:8].copy(), d_dqa, names, kinds)
    else:
        cc = CircuitConstraints(rows.v, None, None, None, names, kinds)
    keys = ("p_head", "p_rod", "p_main", "swing_dp", "swing_high", "fric", "flow", "regen", "tank", "p_out", "p_in")
    values = {key: ev[key].v for key in keys}
    values["pump_p"] = np.stack([p.v for p in ev["pump_p"]], axis=1)
    return cc, build_state(spec, mode, lead, values, rows.v, names)


def function_of(actuator: int, rate: float) -> str:
    """The function name of actuator index 0..3 moving at a rate of this sign."""
    if actuator == 0:
        return "swing"
    return (_EXT if rate >= 0 else _RET)[actuator - 1]
