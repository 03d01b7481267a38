"""Forward simulation of a planned cycle through the dynamic circuit and the closed-chain rigid bodies.

``simulate_cycle(model, result)`` runs the planned cycle (a :class:`~excavator_pin.cycle.CycleResult`) forward
in time and reports whether the hydraulics can follow it. The state (18 numbers with two pumps): the actuated
coordinates ``qa`` (swing rad, strokes m) and rates, the six cylinder chamber pressures, the two swing motor ports
and the pump lines (Pa). Per right-hand side:

* **Rigid bodies** in the actuated coordinates, ``M_a(qa) qa_ddot + h_a(qa, qa_dot) = tau``: one call of the
  projected inverse dynamics (:func:`~excavator_pin.dynamics.inverse_dynamics`, ``Phi = [I; -Jp^-1 Ja]``,
  ``tau_a = Phi^T (M a + h)``) at zero actuated acceleration gives ``h_a`` (gravity, velocity terms,
  payload) and its ``dtau_dqa_ddot`` = ``Phi^T M Phi`` = ``M_a``, because ``tau_a`` is linear in
  ``qa_ddot``; the soil force enters as ``h_a + dtau_dforce f_s``. The tests check ``M_a`` against columns
  of unit-acceleration inverse dynamics and the forward dynamics against ``pin.constraintDynamics`` on the
  cut-open tree, and a passive fall against conservation of energy.
* **Efforts** ``tau`` from the pressures minus friction (:meth:`~excavator_pin.valves.Circuit.efforts`), and
  a stiff end stop (1e8 N/m, 1e5 N s/m) beyond either end of a stroke.
* **Circuit**: :mod:`excavator_pin.valves` (chambers with compressibility, compensated meter-in and
  meter-out orifices, make-up valves, reliefs, a load-sensing line per pump; the merged functions' flow split
  between the pumps as the plan routes it at that time; a line asked for more than its pump gives shares it
  by the machine's ``[circuit] sharing``, priority or proportional, :mod:`excavator_pin.flowsharing`).
* **Loads as planned**: in the dig the soil force of the result's script's soil model at the simulated
  bucket state, with the swept volume (and the bucket's fill, ``dig_fill``) of the planned path at the same
  time; lift the planned payload; dump the payload falling with the simulated bucket angle between the
  planned dump's start and end angles.
* **Valve controller** per function: feedforward of the plan (the spool opening that passes the planned flow
  at the planned pressure drop: the smaller of the compensated meter-in opening for the planned inlet flow
  and the meter-out opening for the planned outlet flow at the planned outlet pressure, so that an
  overrunning load is metered out; while the arm regenerates, the rod's oil leaves through the regeneration
  passage and the meter-out, and the rod return's differential valve, not the meter-out, holds the rod
  ``regen_loss`` above the head, :class:`~excavator_pin.simplan.SimPlan`) plus feedback ``kp e + kv e_dot``
  on the stroke (swing) error, turned into an opening through the section's flow gain; clipped to [-1, 1].

Integration: SciPy ``solve_ivp`` (LSODA by default: the pressures are stiff), output every ``dt_out``; the
right-hand side logs progress every simulated second and stops the run at a wall-time guard (the result then
says so and is not a pass: the figures cover the samples reached, NaN / JSON null where none was, and the verdict
is UNFINISHED unless what was reached already failed). Verdict: FAILED-to-track when a cylinder's stroke error
exceeds ``tol_stroke``, the swing error ``tol_swing``, or any relief's setting is exceeded (main, port, swing).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from .circuitspec import circuit_spec
from .dynamics import inverse_dynamics
from .model import ExcavatorModel
from .simplan import SimPlan, check_phases
from .valves import Circuit, ValveParameters

__all__ = ["SimulationOptions", "SimulationResult", "forward_dynamics", "simulate_cycle"]

log = logging.getLogger(__name__)

_STOP_K, _STOP_C = 1e8, 1e5  # end stops (N/m, N s/m)


@dataclass(frozen=True)
class SimulationOptions:
    """Controller, integrator and verdict settings (SI units).

    Attributes:
        kp: stroke-error gain of the cylinders' valve feedback, 1/s (a velocity correction kp e).
        kv: velocity-error gain of the cylinders (dimensionless).
        kp_swing, kv_swing: the same for the swing (1/s, dimensionless).
        method: ``solve_ivp`` method (LSODA, BDF or Radau: stiff).
        rtol: relative tolerance; atol per state: position 1e-6 (rad, m), rate 1e-5, pressure 10 Pa x atol_scale.
        max_step: largest integrator step (s).
        dt_out: output sample time (s).
        wall_limit: wall-time guard (s).
        tol_stroke: largest acceptable stroke error (m) for a pass; tol_swing: swing error (rad).
        mode: work mode of the pumps.
        phases: phase names to simulate (None = the whole cycle), consecutive in cycle order (checked:
            :func:`~excavator_pin.simplan.check_phases`).
        valves: the dynamic circuit's own parameters.
        sharing: flow sharing of the pump lines, ``"proportional"`` or ``"priority"``; None = the machine's
            ``[circuit] sharing`` (:mod:`excavator_pin.flowsharing`).
    """

    kp: float = 3.0
    kv: float = 1.0
    kp_swing: float = 3.0
    kv_swing: float = 1.0
    method: str = "LSODA"
    rtol: float = 1e-5
    atol_scale: float = 1.0
    max_step: float = 0.01
    dt_out: float = 0.01
    wall_limit: float = 600.0
    tol_stroke: float = 0.05
    tol_swing: float = math.radians(2.0)
    mode: str = "power"
    phases: tuple[str, ...] | None = None
    valves: ValveParameters = field(default_factory=ValveParameters)
    sharing: str | None = None

    def __post_init__(self) -> None:
        if self.phases is not None:
            object.__setattr__(self, "phases", check_phases(self.phases))


@dataclass
class SimulationResult:
    """A simulated run (SI units; N output samples).

    Attributes:
        t: (N,) time (s); phase: (N,) phase labels.
        qa, qa_dot: (N, 4) simulated coordinates and rates; qa_plan: (N, 4) the plan's.
        p_head, p_rod: (N, 3) chamber pressures (Pa); p_swing: (N, 2) swing ports A, B (Pa);
            p_pump: (N, n) pump lines (Pa).
        u: (N, 4) spool openings; q_pump: (N,) pump flow (m^3/s).
        stroke_error_max, stroke_error_rms: (3,) boom, arm, bucket (m); swing_error_max, swing_error_rms (rad).
        peaks: name -> (peak pressure Pa, setting Pa) for the main, port and swing reliefs.
        relief_volume: name -> oil through the main / port / swing reliefs (m^3).
        pump_energy: pump hydraulic energy ``int p_s Q_p dt`` (J); relief_energy (J).
        planned_pump_energy: the steady-state circuit's hydraulic energy of the plan (J).
        failed: the plan was not shown to be followed (a measured failure, or an unfinished run); reasons: why
            (empty when it was followed).
        finished: the integration reached the end (False: the wall-time guard or the integrator stopped; the
            figures then cover the samples reached, NaN = no sample reached).
        verdict: ``"tracked"``, ``"FAILED-to-track"`` (a measured error or relief opening) or ``"UNFINISHED"``
            (stopped early with nothing measured against the plan yet; ``failed`` is True as well).
        planned_duration: the simulated phases' planned duration (s); phases_planned: their names.
        wall_time: s; nfev: right-hand side evaluations.
        tol_stroke, tol_swing: the verdict's tolerances (m, rad).
        per_phase: phase -> ``stroke_max`` (3,) (m) and ``swing_max`` (rad) of that phase's samples.
        peak_at: relief name -> (time s, phase) of its peak pressure.
    """

    t: np.ndarray
    phase: np.ndarray
    qa: np.ndarray
    qa_dot: np.ndarray
    qa_plan: np.ndarray
    p_head: np.ndarray
    p_rod: np.ndarray
    p_swing: np.ndarray
    p_pump: np.ndarray
    u: np.ndarray
    q_pump: np.ndarray
    stroke_error_max: np.ndarray
    stroke_error_rms: np.ndarray
    swing_error_max: float
    swing_error_rms: float
    peaks: dict
    relief_volume: dict
    pump_energy: float
    relief_energy: float
    planned_pump_energy: float
    failed: bool
    reasons: list
    finished: bool
    wall_time: float
    nfev: int
    tol_stroke: float = 0.05
    tol_swing: float = math.radians(2.0)
    per_phase: dict = field(default_factory=dict)
    peak_at: dict = field(default_factory=dict)
    verdict: str = ""
    planned_duration: float = math.nan
    phases_planned: list = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.verdict:
            self.verdict = "FAILED-to-track" if self.failed else "tracked"

    def to_dict(self) -> dict:
        """The summary as JSON-ready numbers (mm, deg, MPa, kJ, L, s; a figure not reached is NaN = JSON null)."""
        names = ("boom", "arm", "bucket")
        return {
            "verdict": self.verdict,
            "failed": self.failed,
            "reasons": list(self.reasons),
            "finished": self.finished,
            "duration_s": float(self.t[-1] - self.t[0]) if len(self.t) else math.nan,
            "planned_duration_s": self.planned_duration,
            "phases_not_reached": [p for p in self.phases_planned if p not in self.per_phase],
            "tracking_mm": {
                n: {"max": 1e3 * float(self.stroke_error_max[i]), "rms": 1e3 * float(self.stroke_error_rms[i])}
                for i, n in enumerate(names)
            },
            "swing_deg": {"max": math.degrees(self.swing_error_max), "rms": math.degrees(self.swing_error_rms)},
            "tolerance": {"stroke_mm": 1e3 * self.tol_stroke, "swing_deg": math.degrees(self.tol_swing)},
            "peak_pressure_MPa": {
                k: {"peak": p / 1e6, "setting": s / 1e6, "at_s": self.peak_at.get(k, (None,))[0]}
                for k, (p, s) in self.peaks.items()
            },
            "per_phase": {
                ph: {
                    "stroke_max_mm": dict(zip(names, (1e3 * float(x) for x in e["stroke_max"]), strict=True)),
                    "swing_max_deg": math.degrees(e["swing_max"]),
                }
                for ph, e in self.per_phase.items()
            },
            "relief_volume_L": {k: 1e3 * v for k, v in self.relief_volume.items()},
            "pump_energy_kJ": self.pump_energy / 1e3,
            "relief_energy_kJ": self.relief_energy / 1e3,
            "planned_pump_energy_kJ": self.planned_pump_energy / 1e3,
            "wall_time_s": self.wall_time,
            "rhs_evaluations": self.nfev,
        }

    def field_log(self, model: ExcavatorModel, comments: list[str] | None = None):
        """The run as a :class:`~excavator_pin.logs.FieldLog` (pressures floored at 0 Pa gauge, as sensors read)."""
        from .logs import FieldLog

        qa = np.clip(self.qa, model.qa_lower, model.qa_upper)
        vr = model.swing.volume_per_radian
        torque = (self.p_swing[:, 0] - self.p_swing[:, 1]) * vr
        notes = [
            "SIMULATED: excavator-pin simulate (forward simulation of a planned cycle through the dynamic circuit),",
            "not measured on a machine. Pressures are the simulated chamber pressures, floored at 0 Pa gauge.",
            *(comments or []),
        ]
        return FieldLog(
            self.t.copy(),
            qa,
            np.maximum(self.p_head, 0.0),
            np.maximum(self.p_rod, 0.0),
            torque,
            self.phase.astype(object),
            notes,
        )


# ------------------------------------------------------------------------------------------------
# rigid bodies
# ------------------------------------------------------------------------------------------------
def _mass_and_bias(model, qa, qa_dot, payload, tip_force):
    res = inverse_dynamics(model, qa, qa_dot, np.zeros(4), payload=payload, derivatives=True)
    h = res.tau_a.copy()
    if tip_force is not None:
        F = tip_force(res.bucket_state) if callable(tip_force) else np.asarray(tip_force, float)
        h = h + res.dtau_dforce @ F
    return res.dtau_dqa_ddot, h, res


def forward_dynamics(
    model: ExcavatorModel,
    qa: np.ndarray,
    qa_dot: np.ndarray,
    tau: np.ndarray,
    *,
    payload=None,
    tip_force=None,
) -> np.ndarray:
    """Actuated accelerations ``qa_ddot = M_a^-1 (tau - h_a)`` of the closed chain (rad/s^2, m/s^2).

    Args:
        model: the machine.
        qa, qa_dot: (4,) swing (rad), strokes (m) and their rates.
        tau: (4,) efforts the actuators apply (swing N m, cylinder forces N, positive extending).
        payload: soil mass in the bucket (kg) or a payload function of the bucket angle; None = 0.
        tip_force: (2,) soil force on the tip in the arm plane (N), or a function of the (6,) bucket state
            returning it; None = none.
    """
    M, h, _ = _mass_and_bias(model, qa, qa_dot, payload, tip_force)
    return np.linalg.solve(M, np.asarray(tau, float) - h)


# ------------------------------------------------------------------------------------------------
# the simulation
# ------------------------------------------------------------------------------------------------
class _WallTimeError(Exception):
    pass


def _derivatives(model, circ: Circuit, y, u, f0, payload, tip, lo, hi) -> np.ndarray:
    """The state's time derivative for spool openings ``u`` (4,) (the right-hand side of both simulations)."""
    S = circ.S
    qa, qd = y[:4], y[4:8]
    ph, pr, pa, pb, ps = y[8:11], y[11:14], y[14], y[15], y[16:]
    s = qa[1:]
    fl = circ.flows(s, ph, pr, np.array(pa), np.array(pb), ps, u, f0)
    dph, dpr, dpa, dpb, dps = circ.pressure_rates(np.clip(s, 0, S), qd[1:], qd[0], ph, pr, pa, pb, ps, fl)
    tau = circ.efforts(ph, pr, pa, pb, qd)
    over, under = np.maximum(s - S, 0.0), np.maximum(-s, 0.0)
    tau[1:] += -_STOP_K * over + _STOP_K * under - _STOP_C * qd[1:] * ((over > 0) | (under > 0))
    M, h, _ = _mass_and_bias(model, np.clip(qa, lo, hi), qd, payload, tip)
    acc = np.linalg.solve(M, tau - h)
    return np.concatenate([qd, acc, dph, dpr, [dpa, dpb], dps])


def _integrate(rhs, t_end, y0, t_eval, opt, atol):
    """``solve_ivp``'s own step loop (same steps, same dense-output samples), keeping the samples reached.

    Returns ``(T (N,), Y (N, n), status, message)``: status 0 = reached ``t_end``, -1 = the integrator failed,
    ``"guard"`` = the wall-time guard stopped it (the samples before that step are kept).
    """
    from scipy.integrate._ivp.ivp import METHODS

    solver = METHODS[opt.method](rhs, 0.0, y0, t_end, rtol=opt.rtol, atol=atol, max_step=opt.max_step)
    ts, ys, i, status, message = [], [], 0, None, ""
    while status is None:
        try:
            message = solver.step()
        except _WallTimeError:
            status = "guard"
            break
        if solver.status == "finished":
            status = 0
        elif solver.status == "failed":
            status = -1
            break
        j = int(np.searchsorted(t_eval, solver.t, side="right"))
        if j > i:
            ts.append(t_eval[i:j])
            ys.append(solver.dense_output()(t_eval[i:j]))
            i = j
    if not ts:
        return np.empty(0), np.empty((0, len(y0))), status, message or ""
    return np.concatenate(ts), np.hstack(ys).T, status, message or ""


def simulate_cycle(
    model: ExcavatorModel, result, options: SimulationOptions | None = None, *, script=None
) -> SimulationResult:
    """Simulate a planned cycle through the dynamic circuit (see the module docstring).

    Args:
        model: the machine the result was planned with.
        result: a :class:`~excavator_pin.cycle.CycleResult`.
        options: controller, integrator and verdict settings.
        script: the result's :class:`~excavator_pin.script.MotionScript` (its soil); None =
            :func:`~excavator_pin.simplan.plan_script` of the result in memory. For a result loaded from a
            folder pass ``plan_script(model, result, folder)``, which looks in the folder first.

    Returns:
        The :class:`SimulationResult` (``failed`` with ``reasons`` when the circuit cannot follow the plan).
    """
    opt = options or SimulationOptions()
    spec = circuit_spec(model)
    circ = Circuit(model, spec, opt.valves, opt.mode, sharing=opt.sharing)
    plan = SimPlan(model, result, circ, opt.phases, opt.mode, script=script)
    lo, hi = model.qa_lower.copy(), model.qa_upper.copy()
    lo[0], hi[0] = -np.inf, np.inf
    gain_e, gain_r = circ.Ah / circ.cap_ext, circ.Ar / circ.cap_ret
    gain_sw = circ.Vr / spec.eta_motor / circ.cap_swing
    start = time.perf_counter()
    deadline = start + opt.wall_limit
    clock = {"next": 1.0, "nfev": 0}

    def control(t, qa, qd):
        q_ref, v_ref, u_ff, phase, f0 = plan.at(t)
        e, ed = q_ref - qa, v_ref - qd
        fb = np.empty(4)
        fb[0] = (opt.kp_swing * e[0] + opt.kv_swing * ed[0]) * gain_sw
        c = opt.kp * e[1:] + opt.kv * ed[1:]
        fb[1:] = c * np.where(c >= 0, gain_e, gain_r)
        return np.clip(u_ff + fb, -1.0, 1.0), phase, f0

    def rhs(t, y):
        clock["nfev"] += 1
        if t >= clock["next"]:
            wall = time.perf_counter() - start
            log.info("simulate: t = %.1f s (wall %.1f s, %d evaluations)", t, wall, clock["nfev"])
            clock["next"] = math.floor(t) + 1.0
        if time.perf_counter() > deadline:  # every call (~0.1 us against the call's ~100 us)
            raise _WallTimeError
        u, phase, f0 = control(t, y[:4], y[4:8])
        payload, tip = plan.loads(t, phase, float(y[0]))
        return _derivatives(model, circ, y, u, f0, payload, tip, lo, hi)

    # initial state: the plan's start with the steady-state pressures
    st = plan.state
    y0 = np.concatenate(
        [
            plan.qa[0],
            plan.qd[0],
            st.p_head[0],
            st.p_rod[0],
            [max(st.swing_dp[0], 0) + spec.return_pressure, max(-st.swing_dp[0], 0) + spec.return_pressure],
            st.pump_pressure[0],
        ]
    )
    t_end = float(plan.t[-1])
    t_eval = np.arange(0.0, t_end + 1e-9, opt.dt_out)
    atol = np.concatenate([np.full(4, 1e-6), np.full(4, 1e-5), np.full(len(y0) - 8, 10.0 * opt.atol_scale)])
    finished, reasons = True, []
    T, Y, status, message = _integrate(rhs, t_end, y0, t_eval, opt, atol)
    if status == "guard":
        finished = False
        reached = f"at t = {T[-1]:.2f} s of {t_end:.2f} s" if len(T) else f"before its first sample (of {t_end:.2f} s)"
        reasons.append(f"unfinished: the wall-time guard of {opt.wall_limit:.3g} s stopped the run {reached}")
    elif status != 0:
        finished = False
        reasons.append(f"the integrator stopped at t = {T[-1] if len(T) else 0:.2f} s: {message}")
    wall = time.perf_counter() - start
    return _summarise(model, plan, circ, opt, T, Y, control, finished, reasons, wall, clock["nfev"])


def _summarise(model, plan, circ, opt, T, Y, control, finished, reasons, wall, nfev) -> SimulationResult:
    spec = circ.spec
    n = len(T)
    ref = np.array([plan.at(t)[0] for t in T]).reshape(n, 4)
    U, phase, F0 = np.zeros((n, 4)), [], np.zeros(n)
    for k in range(n):
        U[k], p, F0[k] = control(T[k], Y[k, :4], Y[k, 4:8])
        phase.append(p)
    qa, qd = Y[:, :4], Y[:, 4:8]
    ph, pr, pa, pb, ps = Y[:, 8:11], Y[:, 11:14], Y[:, 14], Y[:, 15], Y[:, 16:]
    fl = circ.flows(qa[:, 1:], ph, pr, pa, pb, ps, U, F0)
    err = qa - ref
    nan3 = np.full(3, np.nan)  # no sample reached: the figures were not measured (JSON null, "not reached")
    emax = np.max(np.abs(err[:, 1:]), axis=0) if n else nan3
    erms = np.sqrt(np.mean(err[:, 1:] ** 2, axis=0)) if n else nan3
    smax = float(np.max(np.abs(err[:, 0]))) if n else math.nan
    srms = float(np.sqrt(np.mean(err[:, 0] ** 2))) if n else math.nan

    def integral(x):
        return float(np.trapezoid(x, T)) if n > 1 else (0.0 if n else math.nan)

    where = {}

    def peak(x: np.ndarray, name: str) -> float:
        if not n:
            return math.nan
        k = int(np.argmax(np.max(x, axis=1)))
        where[name] = (float(T[k]), phase[k])
        return float(np.max(x[k]))

    peaks = {
        "main relief (pump lines)": (peak(ps, "main relief (pump lines)"), spec.main_relief),
        "port relief (cylinder chambers)": (
            peak(np.concatenate([ph, pr], axis=1), "port relief (cylinder chambers)"),
            spec.port_relief,
        ),
        "swing relief (motor ports)": (
            peak(np.column_stack([pa, pb]), "swing relief (motor ports)"),
            spec.swing_relief,
        ),
    }
    ph_arr = np.array(phase, dtype=object)
    per_phase = {}
    for name in dict.fromkeys(phase):
        sel = ph_arr == name
        e = np.abs(err[sel])
        per_phase[name] = {"stroke_max": e[:, 1:].max(axis=0), "swing_max": float(e[:, 0].max())}
    relief_volume = {
        "main": integral(fl["q_main"].sum(axis=1)) if n else math.nan,
        "port": integral(fl["q_port"].sum(axis=1)) if n else math.nan,
        "swing": integral(fl["q_swing_relief"].sum(axis=1)) if n else math.nan,
    }
    relief_energy = integral(
        (ps * fl["q_main"]).sum(axis=1) + (np.concatenate([ph, pr], axis=1) * fl["q_port"]).sum(axis=1)
        + (np.column_stack([pa, pb]) * fl["q_swing_relief"]).sum(axis=1)
    ) if n else math.nan  # fmt: skip
    st = plan.state
    planned = float(np.trapezoid(st.hydraulic_power, plan.t))
    names = ("boom", "arm", "bucket")
    unfinished = len(reasons)  # the reasons so far say why the run stopped early; the rest are measured
    for i in range(3):
        if emax[i] > opt.tol_stroke:
            reasons.append(f"{names[i]} stroke error {1e3 * emax[i]:.1f} mm > {1e3 * opt.tol_stroke:.1f} mm")
    if smax > opt.tol_swing:
        reasons.append(f"swing error {math.degrees(smax):.2f} deg > {math.degrees(opt.tol_swing):.2f} deg")
    for name, (p, setting) in peaks.items():
        if p > setting:
            t_at, ph_at = where[name]
            over = f"{(p - setting) / 1e3:.0f} kPa" if p - setting >= 0.5e3 else f"{p - setting:.0f} Pa"
            dig = 2 if p - setting >= 5e3 else 4  # enough digits that the peak differs from the setting
            reasons.append(
                f"{name} opened: peak {p / 1e6:.{dig}f} MPa > setting {setting / 1e6:.{dig}f} MPa (by {over}) "
                f"at t = {t_at:.2f} s ({ph_at})"
            )
    return SimulationResult(
        t=T,
        phase=np.array(phase, dtype=object),
        qa=qa,
        qa_dot=qd,
        qa_plan=ref,
        p_head=ph,
        p_rod=pr,
        p_swing=np.column_stack([pa, pb]) if n else np.zeros((0, 2)),
        p_pump=ps,
        u=U,
        q_pump=fl["q_pump"].sum(axis=1) if n else np.zeros(0),
        stroke_error_max=emax,
        stroke_error_rms=erms,
        swing_error_max=smax,
        swing_error_rms=srms,
        peaks=peaks,
        relief_volume=relief_volume,
        pump_energy=integral((ps * fl["q_pump"]).sum(axis=1)) if n else math.nan,
        relief_energy=relief_energy,
        planned_pump_energy=planned,
        failed=bool(reasons) or not finished,
        reasons=reasons,
        verdict="FAILED-to-track" if len(reasons) > unfinished else ("UNFINISHED" if not finished else "tracked"),
        planned_duration=float(plan.t[-1]),
        phases_planned=list(dict.fromkeys(str(x) for x in plan.phase)),
        finished=finished,
        wall_time=wall,
        nfev=nfev,
        tol_stroke=opt.tol_stroke,
        tol_swing=opt.tol_swing,
        per_phase=per_phase,
        peak_at=where,
    )
