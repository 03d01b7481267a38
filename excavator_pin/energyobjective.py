"""The minimum-engine-energy objective (``plan --objective min-energy``) and its solvers.

The objective of a phase is the engine energy through the circuit model (:mod:`excavator_pin.circuit`),
the pumps' shaft energy that :mod:`excavator_pin.energy` books as ``engine``::

    J = (1 / P_ref) integral_0^tf P(tau_a, qa_dot, qa) dt  ~  (tf / P_ref) sum_m w_m P_m,
    P = (p_1 Q_1 + p_2 Q_2) / (eta_v eta_hm)

on the optimiser's grid with its quadrature weights w_m (Simpson), ``p_j`` the load-sensing pressure of
pump j and ``Q_j`` its flow (the merged functions' demand routed to balance the pumps, as
:func:`~excavator_pin.circuit.circuit_state` does), ``P_ref`` the pumps' shaft power at the torque limit
of the work mode (so that J is in seconds at full power, of the order of the min-torque objective).

Derivatives: the circuit's exact forward-mode derivatives of ``p_j`` and of each function's flow with
respect to the efforts, rates and strokes, combined through the pump balance (piecewise linear: its
derivative is exact away from the switch points, where one pump takes all of a merged flow), and chained
to the spline coefficients by the transcription like the constraint rows
(:class:`~excavator_pin.transcription._Problem`, its ``objective`` hook). Computed by the compiled kernel
:mod:`excavator_pin.kernels.energy` (one pass per sample, only what the power needs);
:func:`engine_power_reference` is the same through the numpy Dual reference of the circuit
(:mod:`excavator_pin._dual`, ``circuit._evaluate``), the route the kernel is tested against (1e-10).

Solvers: :func:`solve_min_energy` at a fixed duration (the script's, like min-torque), and
:func:`solve_min_energy_capped`, min-time as a duration cap: the phase's minimum time (direct) times
``cap`` (>= 1), warm-started from the min-time solution. Engine energy falls as a phase is given more
time (the friction, meter-out and the swing brake's losses shrink with the speeds), so a free duration
below the cap would end on it; the cap is the duration.

No energy is minimised for the Table-1 hydraulics: the objective always goes through the circuit.
"""

from __future__ import annotations

import numpy as np

from .circuit import _evaluate, _inputs, _kernel_inputs
from .circuitspec import FUNCTIONS, circuit_spec
from .errors import ExcavatorPinError
from .planner import PhaseResult, solve_min_time_direct, solve_min_torque
from .specs import ExcavatorModel

__all__ = [
    "EngineEnergyObjective",
    "engine_power",
    "engine_power_reference",
    "solve_min_energy",
    "solve_min_energy_capped",
]


def _flows(ev: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """(value (M,), gradient (M, 12)) of each function's pump flow, in FUNCTIONS order."""
    flow = ev["flow"]
    if isinstance(flow, dict):
        return [(flow[f].v, flow[f].g) for f in FUNCTIONS]
    return [(flow.v[:, i], flow.g[:, i, :]) for i in range(len(FUNCTIONS))]  # one stacked (M, F) value


def engine_power(
    model: ExcavatorModel, tau_a: np.ndarray, qa_dot: np.ndarray, qa: np.ndarray | None = None, mode: str = "power"
) -> tuple[np.ndarray, np.ndarray]:
    """The pumps' shaft (engine) power and its derivatives per sample, by the compiled kernel.

    :mod:`excavator_pin.kernels.energy` (compiled or loaded from its cache on the first call of a process);
    :func:`engine_power_reference` is the numpy route it is tested against (the same values to 1e-10).

    Args:
        model: the excavator (its ``[circuit]``, whatever ``[hydraulics] model`` says).
        tau_a: (M, 4) efforts on the mechanism (N m, N); qa_dot: (M, 4) rates (rad/s, m/s).
        qa: (M, 4) strokes for the cushioning, or None.
        mode: work mode.

    Returns:
        ``(P, dP)``: (M,) power (W) and (M, 12) its derivatives with respect to tau_a (4), qa_dot (4)
        and qa (4; zeros when qa is None), in W per (N m, N; rad/s, m/s; rad, m).
    """
    return _engine_power(model, tau_a, qa_dot, qa, mode, True)


def _engine_power(model, tau_a, qa_dot, qa, mode: str, derivatives: bool) -> tuple[np.ndarray, np.ndarray | None]:
    from .kernels import energy as ke

    spec, _, tau, v, qq, has_q, (P, feeds, sets, size, _, _) = _kernel_inputs(model, tau_a, qa_dot, qa, mode)
    M = tau.shape[0]
    out = np.empty(M)
    dout = np.zeros((M, 12)) if derivatives else np.zeros((0, 12))
    ke.get()(
        tau,
        v,
        qq,
        has_q,
        P,
        feeds,
        sets,
        size,
        float(spec.eta_v * spec.eta_hm),
        derivatives,
        out,
        dout,
    )
    return out, (dout if derivatives else None)


def engine_power_reference(
    model: ExcavatorModel, tau_a: np.ndarray, qa_dot: np.ndarray, qa: np.ndarray | None = None, mode: str = "power"
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`engine_power` by the numpy Dual reference of the circuit (``circuit._evaluate``): the test's route.

    Args:
        model: the excavator (its ``[circuit]``, whatever ``[hydraulics] model`` says).
        tau_a: (M, 4) efforts on the mechanism (N m, N); qa_dot: (M, 4) rates (rad/s, m/s).
        qa: (M, 4) strokes for the cushioning, or None.
        mode: work mode.

    Returns:
        ``(P, dP)``: (M,) power (W) and (M, 12) its derivatives with respect to tau_a (4), qa_dot (4)
        and qa (4; zeros when qa is None), in W per (N m, N; rad/s, m/s; rad, m).
    """
    spec = circuit_spec(model)
    spec.pump_flow_max(mode)  # checks the mode
    _, tau, v, q = _inputs(model, tau_a, qa_dot, qa)
    ev = _evaluate(model, spec, tau, v, q, mode)
    flows = _flows(ev)
    pumps = [(p.v, p.g) for p in ev["pump_p"]]
    n = spec.pump_count
    M = tau.shape[0]
    Qv = [np.zeros(M) for _ in range(n)]
    Qg = [np.zeros((M, 12)) for _ in range(n)]
    sv, sg = np.zeros(M), np.zeros((M, 12))  # the flow both pumps may take (two pumps)
    for f, (fv, fg) in zip(FUNCTIONS, flows, strict=True):
        p = spec.pumps[f]
        if len(p) == 1:
            Qv[p[0]] = Qv[p[0]] + fv
            Qg[p[0]] = Qg[p[0]] + fg
        elif n == 2:
            sv, sg = sv + fv, sg + fg
        else:
            for j in p:
                Qv[j] = Qv[j] + fv / len(p)
                Qg[j] = Qg[j] + fg / len(p)
    if n == 2:  # balance: q1 = clip(total / 2, Q1, Q1 + shared), q2 = total - q1 (circuitstate.balanced_flows)
        tv, tg = Qv[0] + Qv[1] + sv, Qg[0] + Qg[1] + sg
        lo, hi = Qv[0], Qv[0] + sv
        below, above = tv / 2 < lo, tv / 2 > hi
        q1v = np.clip(tv / 2, lo, hi)
        q1g = np.where(below[:, None], Qg[0], np.where(above[:, None], Qg[0] + sg, tg / 2))
        Qv, Qg = [q1v, tv - q1v], [q1g, tg - q1g]
    eta = spec.eta_v * spec.eta_hm
    P = sum(pv * qv for (pv, _), qv in zip(pumps, Qv, strict=True)) / eta
    dP = sum(pg * qv[:, None] + qg * pv[:, None] for (pv, pg), qv, qg in zip(pumps, Qv, Qg, strict=True)) / eta
    if q is None:
        dP[:, 8:] = 0.0
    return np.asarray(P, float), np.asarray(dP, float)


class EngineEnergyObjective:
    """The transcription's objective hook: per-sample integrand ``P / P_ref`` (1/s x s = dimensionless).

    Called by :class:`~excavator_pin.transcription._Problem` as ``obj(Q, V, tau, derivatives)`` with the
    samples of positions Q, rates V (M, 4) and the client's efforts tau (M, 4); returns ``(j, (dj_dq,
    dj_dv, dj_dtau))``, j (M,) and each partial (M, 4) (None without derivatives). The transcription
    forms ``J = tf sum_m w_m j_m`` and chains the partials through the spline maps and ``d tau``.

    Args:
        model: the excavator.
        mode: the circuit's work mode.
        cushion: pass the strokes (end-of-stroke cushioning), as :func:`~excavator_pin.energy.cycle_energy`.
    """

    def __init__(self, model: ExcavatorModel, mode: str = "power", cushion: bool = True):
        self.model, self.mode, self.cushion = model, mode, cushion
        self.p_ref = circuit_spec(model).shaft_power_limit(mode)  # W; also checks the mode

    def __call__(self, Q: np.ndarray, V: np.ndarray, tau: np.ndarray, derivatives: bool):
        P, dP = _engine_power(self.model, tau, V, Q if self.cushion else None, self.mode, derivatives)
        j = P / self.p_ref
        if not derivatives:
            return j, None
        d = dP / self.p_ref
        return j, (d[:, 8:12], d[:, 4:8], d[:, 0:4])


def _objective(client, work_mode: str | None) -> EngineEnergyObjective:
    model = getattr(client, "model", None)
    if model is None:
        raise ExcavatorPinError("min-energy: the planning client has no excavator model (the circuit's energy)")
    return EngineEnergyObjective(model, work_mode or getattr(client, "work_mode", "power"))


def solve_min_energy(client, bc, tf: float, *, work_mode: str | None = None, **kw) -> PhaseResult:
    """Minimum engine energy at a fixed duration tf (s); keywords as :func:`~excavator_pin.planner.solve_min_torque`.

    The result's ``mode`` is "min-energy"; its ``objective`` / ``avg_sq_torque`` stay the squared-torque
    figures of the re-check grid (the energy is the cycle's :func:`~excavator_pin.energy.cycle_energy`).
    """
    r = solve_min_torque(client, bc, tf, objective=_objective(client, work_mode), **kw)
    r.mode = "min-energy"
    return r


def solve_min_energy_capped(
    client, bc, tf_guess: float, *, cap: float = 1.1, work_mode: str | None = None, options=None, **kw
) -> PhaseResult:
    """Minimum engine energy with min-time as a duration cap: at ``cap`` x the phase's minimum time.

    The minimum time is :func:`~excavator_pin.planner.solve_min_time_direct`'s from ``tf_guess``; the
    min-energy solve starts from its solution. A failed min-time solve is returned as it is (its message
    says so). ``solve_time`` and ``iterations`` count both solves.
    """
    if not (np.isfinite(cap) and cap >= 1.0):
        raise ExcavatorPinError(f"min-energy duration cap: expected a factor >= 1 of the minimum time, got {cap!r}")
    d = solve_min_time_direct(client, bc, tf_guess, options=options, **kw)
    if not d.success:
        return d
    kw = {k: v for k, v in kw.items() if k not in ("x0", "guess")}
    r = solve_min_energy(client, bc, cap * d.tf, work_mode=work_mode, options=options, x0=d._x, **kw)
    r.solve_time += d.solve_time
    r.iterations += d.iterations
    r.message += f" (min-energy at {cap:g} x the minimum time {d.tf:.3f} s)"
    return r
