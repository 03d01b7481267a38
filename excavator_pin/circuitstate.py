"""The hydraulic circuit's steady state per sample: pressures, flows, pump balance, power.

Units: Pa (gauge), m^3/s, W, N m, N. A :class:`CircuitState` is the record
behind the constraint rows of :mod:`excavator_pin.circuit` (which re-exports
it): chamber and inlet pressures of the cylinders, the swing motor's pressure
difference, the flow each function of
:data:`~excavator_pin.circuitspec.FUNCTIONS` draws, regenerates and returns to
tank, the pump pressures and flows, and the power:

* pump flows (:func:`balanced_flows`): each function draws from the pumps of
  ``[circuit] pumps``; a function fed by one pump loads it, and with two
  pumps the merged (confluence) demand is routed to balance them,
  ``Q_1 = clip(total / 2, Q_1,own, Q_1,own + shared)``, ``Q_2 = total - Q_1``
  (more pumps: shared equally);
* hydraulic power ``W_h = sum_j p_j Q_j`` (W); the pumps' input (shaft) power
  ``W_h / (eta_v eta_hm)`` and torque ``W_shaft / omega`` at the work mode's
  engine speed ``omega`` (rad/s);
* :func:`actuator_flows`: the pump flow of each actuator (swing, boom, arm,
  bucket), the sum of its two functions' flows.

:func:`build_state` assembles the record from the evaluated values, of the
compiled kernel (:func:`kernel_values` names the columns of its state array)
or of the numpy reference; the arithmetic is the same for both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .circuitspec import FUNCTIONS, CircuitSpec

__all__ = ["CircuitState", "actuator_flows", "balanced_flows", "build_state", "kernel_values"]


@dataclass(frozen=True)
class CircuitState:
    """The circuit's steady state per sample (SI units; leading shape ``...`` of the inputs).

    Attributes:
        p_head, p_rod: (..., 3) chamber pressures (Pa gauge).
        p_inlet: (..., 3) inlet-side pressure of each cylinder (the side the pump feeds), Pa.
        swing_dp: (...) swing motor pressure difference ``tau_h / V`` (Pa, signed); swing_high: its high port.
        function_flow: (..., 7) pump flow each function of :data:`FUNCTIONS` draws (m^3/s).
        regen_flow: (..., 7) flow regenerated from outlet to inlet (m^3/s).
        tank_flow: (..., 7) outlet flow to tank (m^3/s); outlet_pressure: (..., 7) its pressure (Pa).
        inlet_pressure: (..., 7) each function's inlet pressure (Pa).
        pump_pressure, pump_flow: (..., n) per pump (Pa, m^3/s; the demands routed to balance the pumps).
        hydraulic_power: (...) ``sum p_j Q_j`` (W); shaft_power: the pumps' input power (W);
        pump_torque: (...) their input torque (N m) at the mode's speed.
        friction: (..., 4) friction effort of each actuator (N m, N), opposing the motion.
        ratios, names: the constraint rows (as :func:`~excavator_pin.circuit.circuit_constraints`).
    """

    p_head: np.ndarray
    p_rod: np.ndarray
    p_inlet: np.ndarray
    swing_dp: np.ndarray
    swing_high: np.ndarray
    function_flow: np.ndarray
    regen_flow: np.ndarray
    tank_flow: np.ndarray
    outlet_pressure: np.ndarray
    inlet_pressure: np.ndarray
    pump_pressure: np.ndarray
    pump_flow: np.ndarray
    hydraulic_power: np.ndarray
    shaft_power: np.ndarray
    pump_torque: np.ndarray
    friction: np.ndarray
    ratios: np.ndarray
    names: list[str]


def actuator_flows(state: CircuitState) -> np.ndarray:
    """Pump flow each actuator draws (..., 4) (swing, boom, arm, bucket; m^3/s): its two functions' flows."""
    f = state.function_flow
    return np.stack([f[..., 6], f[..., 0] + f[..., 1], f[..., 2] + f[..., 3], f[..., 4] + f[..., 5]], axis=-1)


def balanced_flows(spec: CircuitSpec, flows: dict[str, np.ndarray]) -> np.ndarray:
    """Pump flows (M, n) with the merged functions' demand routed to balance the pumps."""
    n = spec.pump_count
    M = next(iter(flows.values())).shape[0]
    Q = np.zeros((M, n))
    shared = np.zeros(M)
    for f in FUNCTIONS:
        p = spec.pumps[f]
        if len(p) == 1:
            Q[:, p[0]] += flows[f]
        elif n == 2:
            shared += flows[f]
        else:
            for j in p:
                Q[:, j] += flows[f] / len(p)
    if n == 2:
        total = Q.sum(axis=1) + shared
        q1 = np.clip(total / 2, Q[:, 0], Q[:, 0] + shared)
        Q = np.column_stack([q1, total - q1])
    return Q


def kernel_values(S: np.ndarray) -> dict:
    """The state values (name -> (M, ...) views) of the kernel's state array ``S``."""
    from .kernels import circuit as kc

    F = len(FUNCTIONS)
    cols = {
        key: S[:, off : off + F]
        for key, off in (
            ("flow", kc.S_FLOW),
            ("regen", kc.S_REGEN),
            ("tank", kc.S_TANK),
            ("p_out", kc.S_POUT),
            ("p_in", kc.S_PIN),
        )
    }
    return {
        "p_head": S[:, kc.S_PHEAD : kc.S_PHEAD + 3],
        "p_rod": S[:, kc.S_PROD : kc.S_PROD + 3],
        "p_main": S[:, kc.S_PMAIN : kc.S_PMAIN + 3],
        "swing_dp": S[:, kc.S_DP],
        "swing_high": S[:, kc.S_HIGH],
        "fric": S[:, kc.S_FRIC : kc.S_FRIC + 4],
        "pump_p": S[:, kc.S_PUMP :],
        **cols,
    }


def build_state(
    spec: CircuitSpec, mode: str, lead: tuple, ev: dict, ratios: np.ndarray, names: list[str]
) -> CircuitState:
    """The :class:`CircuitState` of the evaluated values ``ev`` (arrays, per sample)."""

    def shape(x: np.ndarray, *tail: int) -> np.ndarray:
        return np.ascontiguousarray(x).reshape(*lead, *tail)

    flows = {f: ev["flow"][:, i] for i, f in enumerate(FUNCTIONS)}
    pump_p = ev["pump_p"]
    pump_q = balanced_flows(spec, flows)
    hyd = (pump_p * pump_q).sum(axis=1)
    omega = spec.engine_speed[mode]
    shaft = hyd / (spec.eta_v * spec.eta_hm)
    F = len(FUNCTIONS)
    return CircuitState(
        p_head=shape(ev["p_head"], 3),
        p_rod=shape(ev["p_rod"], 3),
        p_inlet=shape(ev["p_main"], 3),
        swing_dp=shape(ev["swing_dp"]),
        swing_high=shape(ev["swing_high"]),
        function_flow=shape(ev["flow"], F),
        regen_flow=shape(ev["regen"], F),
        tank_flow=shape(ev["tank"], F),
        outlet_pressure=shape(ev["p_out"], F),
        inlet_pressure=shape(ev["p_in"], F),
        pump_pressure=shape(pump_p, spec.pump_count),
        pump_flow=shape(pump_q, spec.pump_count),
        hydraulic_power=shape(hyd),
        shaft_power=shape(shaft),
        pump_torque=shape(shaft / omega),
        friction=shape(ev["fric"], 4),
        ratios=shape(ratios, len(names)),
        names=names,
    )
