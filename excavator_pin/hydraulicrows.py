"""The phase client's hydraulic constraint rows: the paper's Table 1 or the circuit model's.

:class:`~excavator_pin.constraints.ExcavatorPhaseClient` asks one of two row
sets of its efforts ``tau`` (M, 4) (N for the cylinders, N m for the swing)
and rates ``v`` (M, 4) (m/s, rad/s), each row a ratio that must be <= 1, with
its exact derivatives (M, R, 4) in ``tau`` (``d_tau``), ``v`` (``d_v``) and, for
the circuit, ``qa`` (``d_q``, the cushioning):

* Table 1 (:func:`table1_rows`): ``pressure``, the head and rod pressures
  ``F / A_head`` and ``-F / A_rod`` within the relief pressure ``P`` (Pa)
  and the swing torque within ``tau_swing_max``; ``flow``, each actuator's
  pump flow ``A v`` (m^3/s; A in m^2, or the swing motor's m^3/rad) within
  its valve share, both directions; ``total_flow``, ``sum |A v| <= Q_max``
  written exactly as the 16 sign combinations of the piecewise-linear sum
  (:data:`_SIGNS`); ``power``, ``sum max(tau_i v_i, 0) <= W_max`` (W) exactly
  as the 15 non-empty subsets of actuators (:data:`_SUBSETS`).
* The circuit (:func:`circuit_rows`,
  :func:`excavator_pin.circuit.circuit_evaluation_lazy` at the client's work
  mode): ``pressure`` (main relief on the load-sensing signal, port reliefs,
  swing relief), ``flow`` (spool flows, pump flows with confluence and
  regeneration) and ``pump_torque`` (the pumps' P-Q hyperbola); the pressure
  and pump-torque rows held at ``reserve`` of their limits (ratio / reserve).

:func:`circuit_flow_bounds` gives the circuit's least pump flow per unit rate
for the client's lower bound on a motion's duration
(:meth:`~excavator_pin.constraints.ExcavatorPhaseClient.min_duration`), and
:func:`circuit_extra` the circuit's chamber pressures, flows and pump power
for an evaluation's ``extra``.
"""

from __future__ import annotations

import functools
import itertools

import numpy as np

from .circuit import actuator_flows, circuit_evaluation_lazy, function_of
from .circuitspec import circuit_spec
from .errors import ExcavatorPinError
from .limits import Limits
from .model import ExcavatorModel
from .problem import Constraint

__all__: list[str] = []

#: the circuit's row kinds -> the client's constraint names
_CIRCUIT_KINDS = {"pressure": "pressure", "flow": "flow", "torque": "pump_torque"}


_SIGNS = np.array(list(itertools.product((0, 1), repeat=4)))  # 16 sign combinations
_SUBSETS = np.array([s for s in itertools.product((0, 1), repeat=4) if any(s)], dtype=float)  # 15 subsets

#: the entries of an evaluation's ``extra`` taken from the circuit's state record
CIRCUIT_EXTRA = ("p_head", "p_rod", "flow", "power_total", "pump_pressure", "pump_flow")


def circuit_extra(state) -> dict:
    """The circuit's entries of ``extra`` (:data:`CIRCUIT_EXTRA`) from the state function of its evaluation."""
    st = state()
    return {
        "p_head": st.p_head,
        "p_rod": st.p_rod,
        "flow": actuator_flows(st),
        "power_total": st.hydraulic_power,
        "pump_pressure": st.pump_pressure,
        "pump_flow": st.pump_flow,
    }


def circuit_flow_bounds(model: ExcavatorModel, work_mode: str, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Per actuator moving by dq: least pump flow per unit rate (m^3/m, m^3/rad), its largest flow (m^3/s),
    and all pumps' flow (m^3/s), from the circuit parameters."""
    spec = circuit_spec(model)
    qmax = spec.pump_flow_max(work_mode)
    area, share = np.empty(4), np.empty(4)
    for i in range(4):
        f = function_of(i, float(dq[i]))
        if i == 0:
            area[i] = model.swing.volume_per_radian / spec.eta_motor
        else:
            c = model.cylinders[i - 1]
            extend = dq[i] >= 0
            rho = spec.regeneration.get(f, 0.0)
            area[i] = c.head_area - rho * c.rod_area if extend else (1.0 - rho) * c.rod_area
        share[i] = min(spec.spool_flow[f], len(spec.pumps[f]) * qmax)
    return area, share, spec.pump_count * qmax


def table1_rows(
    model: ExcavatorModel,
    limits: Limits,
    head: np.ndarray,
    rod: np.ndarray,
    flow_share: np.ndarray,
    tau: np.ndarray,
    v: np.ndarray,
) -> list[Constraint]:
    """The paper's Table-1 pressure / torque, flow, total-flow and power rows on (M, 4) efforts and rates.

    Args:
        model: the excavator.
        limits: the resolved limits (:meth:`Limits.resolved`).
        head, rod: the cylinders' head and rod areas (3,) (m^2).
        flow_share: each actuator's flow share (4,) (m^3/s), swing first.
        tau: efforts (M, 4) (N m, N).
        v: rates (M, 4) (rad/s, m/s).

    Returns:
        the ``pressure`` (M, 8), ``flow`` (M, 8), ``total_flow`` (M, 16) and ``power`` (M, 15) rows.
    """
    L, na = limits, model.na
    M = tau.shape[0]
    cons = []
    # pressure / torque
    P = L.relief_pressure
    ratio = np.concatenate(
        [
            tau[:, 1:] / (P * head),
            -tau[:, 1:] / (P * rod),
            tau[:, :1] / L.swing_torque,
            -tau[:, :1] / L.swing_torque,
        ],
        axis=1,
    )
    d_tau = np.zeros((M, 8, na))
    for i in range(3):
        d_tau[:, i, i + 1] = 1.0 / (P * head[i])
        d_tau[:, 3 + i, i + 1] = -1.0 / (P * rod[i])
    d_tau[:, 6, 0] = 1.0 / L.swing_torque
    d_tau[:, 7, 0] = -1.0 / L.swing_torque
    labels = [f"{c.name} head pressure" for c in model.cylinders] + [f"{c.name} rod pressure" for c in model.cylinders]
    cons.append(Constraint("pressure", ratio, d_tau=d_tau, labels=[*labels, "swing torque +", "swing torque -"]))
    # flows: per actuator (both directions) and total (16 sign combinations)
    Vr = model.swing.volume_per_radian
    up = np.concatenate([[Vr], head])  # flow per unit rate, positive direction
    down = np.concatenate([[Vr], rod])  # negative direction
    ratio = np.concatenate([v * up / flow_share, -v * down / flow_share], axis=1)
    d_v = np.zeros((M, 8, na))
    for i in range(na):
        d_v[:, i, i] = up[i] / flow_share[i]
        d_v[:, na + i, i] = -down[i] / flow_share[i]
    names = ["swing", *(c.name for c in model.cylinders)]
    cons.append(
        Constraint("flow", ratio, d_v=d_v, labels=[f"{n} flow +" for n in names] + [f"{n} flow -" for n in names])
    )
    coef = np.where(_SIGNS == 0, up, -down) / L.max_total_flow  # (16, na)
    cons.append(
        Constraint("total_flow", v @ coef.T, d_v=np.broadcast_to(coef, (M, 16, na)).copy(), labels=["pump flow"] * 16)
    )
    # power (15 subsets)
    pw = tau * v
    cons.append(
        Constraint(
            "power",
            pw @ _SUBSETS.T / L.power_limit,
            d_tau=_SUBSETS[None] * v[:, None, :] / L.power_limit,
            d_v=_SUBSETS[None] * tau[:, None, :] / L.power_limit,
            labels=["hydraulic power"] * 15,
        )
    )
    return cons


def circuit_rows(
    model: ExcavatorModel,
    work_mode: str,
    reserve: float,
    q: np.ndarray,
    tau: np.ndarray,
    v: np.ndarray,
    derivatives: bool = True,
):
    """The circuit model's rows (:func:`excavator_pin.circuit.circuit_constraints`), one constraint per kind.

    Kinds: ``pressure`` (main relief on the load-sensing signal, port reliefs, swing relief), ``flow``
    (spool flows, the pumps' flow by Hall's condition), ``pump_torque`` (the P-Q hyperbola of the shared
    torque limit at the work mode's speed); with the cushioning's position derivative in ``d_q``.
    Without ``derivatives`` the ratios only (the circuit's value-only path: the same values).

    Args:
        model: the excavator.
        work_mode: the circuit's work mode (``"power"``, ``"heavy"``, ``"economy"``).
        reserve: the fraction of their limits the pressure and pump-torque rows are held at (0, 1].
        q, tau, v: positions (M, 4) (rad, m), efforts (M, 4) (N m, N) and rates (M, 4) (rad/s, m/s).
        derivatives: with ``d_q``, ``d_v`` and ``d_tau`` (M, R, 4).

    Returns:
        (constraints, a function of no arguments returning the
        :class:`~excavator_pin.circuit.CircuitState` of the same evaluation, built on its first call).
    """
    cc, state = circuit_evaluation_lazy(model, tau, v, work_mode, qa=q, derivatives=derivatives)
    cons = []
    for name, idx, labels, k in _circuit_layout(tuple(cc.names), tuple(cc.kinds), reserve):
        # the reserve: pressures and pump torque held at that fraction of their limits (ratio / reserve);
        # k = 1 is skipped (the same numbers: x * 1.0 == x)
        scaled = (lambda a: a) if k == 1.0 else (lambda a, k=k: k * a)
        if not derivatives:
            cons.append(Constraint(name, scaled(cc.ratios[:, idx]), labels=list(labels)))
        else:
            d_q = scaled(cc.d_dqa[:, idx])
            cons.append(
                Constraint(
                    name,
                    scaled(cc.ratios[:, idx]),
                    d_q=d_q if d_q.any() else None,
                    d_v=scaled(cc.d_dqa_dot[:, idx]),
                    d_tau=scaled(cc.d_dtau[:, idx]),
                    labels=list(labels),
                )
            )
    return cons, state


@functools.lru_cache(maxsize=32)
def _circuit_layout(names: tuple[str, ...], kinds: tuple[str, ...], reserve: float) -> list[tuple]:
    """Per constraint of the circuit's rows: (name, row indices, labels, reserve factor); cached per layout."""
    unknown = sorted(set(kinds) - set(_CIRCUIT_KINDS))
    if unknown:
        raise ExcavatorPinError(f"circuit_constraints returned rows of unknown kinds {unknown}")
    kinds_a = np.asarray(kinds)
    out = []
    for kind, name in _CIRCUIT_KINDS.items():
        idx = np.flatnonzero(kinds_a == kind)
        k = 1.0 / reserve if kind in ("pressure", "torque") else 1.0
        if idx.size:
            labels = tuple(names[i] for i in idx)
            if np.array_equal(idx, np.arange(idx[0], idx[-1] + 1)):  # contiguous: a view, not a copy
                idx = slice(int(idx[0]), int(idx[-1]) + 1)
            out.append((name, idx, labels, k))
    return out
