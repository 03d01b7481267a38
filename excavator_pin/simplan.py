"""The planned cycle as the forward simulation uses it: one time axis, the loads and the valves' feedforward.

:class:`SimPlan` joins the phases of a :class:`~excavator_pin.cycle.CycleResult` (or the consecutive ones
asked for) on one time axis, interpolates the plan linearly between its dense samples, gives the dig's soil
force (the script's soil model at the simulated bucket state, with the planned path's swept volume and fill
at the same time), the lift's payload and the dump's falling payload, and computes the valve feedforward of
:mod:`excavator_pin.simulate` from the steady-state circuit (:func:`~excavator_pin.circuit.circuit_state`)
of the plan: the opening that passes the planned flow at the planned pressure drop (the smaller of the
meter-in's and the meter-out's; while the arm regenerates, the meter-out with the regeneration passage beside
it, holding only what the load needs with the head at 0, since the differential valve holds the rod
``regen_loss`` above the head), and the planner's balanced split of the merged functions' flow between the
pumps. SI units.

:func:`plan_script` finds the motion script a result was planned with (relative to its result folder, then
the path its provenance records, checked by the recorded SHA-256); :func:`check_phases` refuses a phase list
that is not a run of consecutive phases in cycle order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .circuit import circuit_state
from .circuitspec import FUNCTIONS
from .dynamics import inverse_dynamics_trajectory
from .errors import ExcavatorPinError
from .model import ExcavatorModel
from .valves import Circuit

__all__ = ["SimPlan", "bucket_states", "check_phases", "plan_script"]


class SimPlan:
    """The planned cycle on one time axis, its loads and the valves' feedforward.

    Args:
        model: the machine; result: the :class:`~excavator_pin.cycle.CycleResult`; circ: the dynamic circuit;
        wanted: the phase names to join (None = all), consecutive in cycle order (:func:`check_phases`);
        mode: the work mode of the steady-state circuit; script: the result's motion script (its soil), None =
        :func:`plan_script` of the result without a folder.
    """

    def __init__(self, model: ExcavatorModel, result, circ: Circuit, wanted=None, mode: str = "power", script=None):
        from .kinematics import bucket_pose
        from .soil import SoilModel, swept_volume
        from .tasks import dumping, soil_payload

        if wanted is not None:
            check_phases(wanted)
        phases = [p for p in result.phases if wanted is None or p.phase in wanted]
        if not phases:
            raise ExcavatorPinError(f"simulate: no phase of {wanted} in the result")
        t, qa, qd, tau, ph = [], [], [], [], []
        t0 = 0.0
        self.bounds = {}
        for p in phases:
            k0 = 1 if t else 0
            t.append(t0 + p.t[k0:])
            qa.append(p.qa[k0:])
            qd.append(p.qa_dot[k0:])
            tau.append(p.tau_a[k0:])
            ph += [p.phase] * (len(p.t) - k0)
            self.bounds[p.phase] = (t0, t0 + p.tf)
            t0 += p.tf
        self.t, self.qa, self.qd, self.tau = (np.concatenate(x) for x in (t, qa, qd, tau))
        self.phase = np.array(ph, dtype=object)
        self.model, self.circ = model, circ
        names = [p.phase for p in phases]
        if script is None:
            script = plan_script(model, result)
        self.soil = self.vs = None
        payload = 0.0
        dig = next((p for p in result.phases if p.phase == "dig"), None)
        if dig is not None:
            payload = min(dig.swept_volume, model.bucket.capacity) * script.soil.gamma
        if "dig" in names:
            self.soil = SoilModel.for_bucket(script.soil, script.terrain, model.bucket).filling(model.bucket.capacity)
            states = bucket_states(model, dig.qa, dig.qa_dot)
            self.vs_t = self.bounds["dig"][0] + dig.t
            self.vs = swept_volume(self.soil.terrain, self.soil.width, states[:, :2], swing=dig.qa[:, 0])
            self.fill = soil_payload(self.vs, script.soil.gamma, model.bucket.capacity)[0]
        self.payload = payload
        self.dump = None
        if "dump" in names and payload > 0:
            d = next(p for p in phases if p.phase == "dump")
            self.dump = dumping(payload, bucket_pose(model, d.qa[0]).angle, bucket_pose(model, d.qa[-1]).angle)
        self.u_ff = self._feedforward(mode)

    def _feedforward(self, mode: str) -> np.ndarray:
        c, model = self.circ, self.model
        st = circuit_state(model, self.tau, self.qd, mode, qa=self.qa)
        sp, cd = c.spec, c.par.cd
        s = self.qa[:, 1:]
        v = self.qd[:, 1:]
        ce, cr = c.cushion(s)
        ext = v >= 0
        # compressibility: the inlet chamber's oil compressed as its planned pressure rises, V / beta dp/dt
        beta = c.par.bulk_modulus
        p_in = np.where(ext, st.p_head, st.p_rod)
        v_in = np.where(ext, c.V0h + c.Ah * s, c.V0r + c.Ar * (c.S - s))
        q_c = np.maximum(v_in / beta * np.gradient(p_in, self.t, axis=0), 0.0)
        q_in = np.where(ext, c.Ah * v, -c.Ar * v) + q_c
        # the regeneration valves open as the plan's steady state has them (1 below the arm's cut-off)
        rg = st.regen_flow
        g_e = rg[:, 0:6:2] / np.maximum(c.rho_ext * c.Ar * np.maximum(v, 0.0), 1e-9)
        g_r = rg[:, 1:6:2] / np.maximum(c.rho_ret * c.Ar * np.maximum(-v, 0.0), 1e-9)
        cap_e, cap_r = c.inlet_capacity(np.clip(g_e, 0.0, 1.0), np.clip(g_r, 0.0, 1.0))
        u_in = np.where(ext, q_in / cap_e, q_in / cap_r)
        # the meter-out for the planned outlet flow at the planned outlet pressure (an overrunning load is held by
        # it). While the arm regenerates, its rod's oil leaves by two paths, both opening with the spool: the
        # compensated passage to the head (gate q_reg_ext per unit opening) and the return to tank, whose
        # differential valve holds the rod regen_loss above the head; the meter-out orifice then only holds
        # what the load needs with the head at 0, p_r - (A_h / A_r) p_h = -F_h / A_r (an overrunning arm; a
        # resisting load leaves it nothing, and the meter-in sets the opening)
        gate_e = np.clip(g_e, 0.0, 1.0)
        q_out = np.where(ext, c.Ar * v, -c.Ah * v)
        p_out = np.where(ext, st.p_rod - gate_e * c.Ah / c.Ar * np.maximum(st.p_head, 0.0), st.p_head)
        gain = cd * c.a_out * np.where(ext, ce, cr) * c.root(np.maximum(p_out - sp.return_pressure, 1e3))
        u_out = q_out / (gain + np.where(ext, gate_e * c.q_reg_ext, 0.0))
        u = np.where(ext, 1.0, -1.0) * np.minimum(u_in, u_out)
        w = self.qd[:, 0]
        p_hi = st.inlet_pressure[:, 6]
        qm = c.Vr * np.abs(w) / sp.eta_motor + np.maximum(c.par.swing_port_volume / beta * np.gradient(p_hi, self.t), 0)
        b_sw = st.outlet_pressure[:, 6]
        braking = st.swing_dp * w < 0
        p_o = b_sw + np.where(braking, np.abs(st.swing_dp), 0.0)
        out_gain = cd * c.a_out * c.root(np.maximum(p_o - sp.return_pressure, 1e3))
        u_sw = np.minimum(qm / c.cap_swing, c.Vr * np.abs(w) / out_gain)
        self.state = st
        # the plan's balanced routing of the merged functions: the share of their flow pump 1 delivers
        sp_p = sp.pumps
        ff = st.function_flow
        merged = np.array([len(sp_p[f]) > 1 for f in FUNCTIONS])
        own0 = np.array([sp_p[f] == (0,) for f in FUNCTIONS])
        shared = ff[:, merged].sum(axis=1)
        f0 = (st.pump_flow[:, 0] - ff[:, own0].sum(axis=1)) / np.maximum(shared, 1e-9)
        self.f0 = np.where(shared > 1e-6, np.clip(f0, 0.0, 1.0), 0.5)
        return np.clip(np.column_stack([np.sign(w) * u_sw, u]), -1.0, 1.0)

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, str, float]:
        """Planned qa, qa_dot, feedforward opening, phase and confluence split at time t."""
        T = self.t
        k = int(np.clip(np.searchsorted(T, t) - 1, 0, len(T) - 2))
        a = (t - T[k]) / (T[k + 1] - T[k])
        a = min(max(a, 0.0), 1.0)
        lerp = lambda x: x[k] + a * (x[k + 1] - x[k])  # noqa: E731
        return lerp(self.qa), lerp(self.qd), lerp(self.u_ff), self.phase[k + (1 if a > 0.5 else 0)], lerp(self.f0)

    def loads(self, t: float, phase: str, swing: float):
        """(payload, tip_force) arguments of the dynamics at time t."""
        if phase == "dig" and self.soil is not None:
            vs = float(np.interp(t, self.vs_t, self.vs))
            m = float(np.interp(t, self.vs_t, self.fill))
            soil = self.soil

            def force(state: np.ndarray) -> np.ndarray:
                return soil.force(state[None], np.array([vs]), np.array([swing]))[0][0]

            return m, force
        if phase == "lift":
            return self.payload, None
        if phase == "dump" and self.dump is not None:
            return self.dump.payload_at, None
        return 0.0, None


def bucket_states(model: ExcavatorModel, qa: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """(N, 6) bucket states of (N, 4) coordinates and rates."""
    return inverse_dynamics_trajectory(model, qa, qd, np.zeros_like(qa)).bucket_state


def check_phases(phases, what: str = "phases") -> tuple[str, ...]:
    """The phase names as a tuple, refused unless they are consecutive phases in cycle order.

    A simulation joins its phases end to start on one time axis, so ``dig,dump`` (the lift left out) or
    ``return,dig`` (the next cycle's dig) would make the plan jump and read as a tracking failure.

    Args:
        phases: phase names out of :data:`~excavator_pin.script.PHASE_ORDER`; what: the option or field named
            in the error.

    Raises:
        ExcavatorPinError: empty, an unknown or repeated name, or not a consecutive run in cycle order.
    """
    from .script import PHASE_ORDER

    names = tuple(phases)
    order = ", ".join(PHASE_ORDER)
    unknown = [p for p in names if p not in PHASE_ORDER]
    if not names or unknown:
        raise ExcavatorPinError(f"{what}: expected phase names out of {order}, got {list(names)}")
    k = PHASE_ORDER.index(names[0])
    if names != tuple(PHASE_ORDER[k : k + len(names)]):
        raise ExcavatorPinError(
            f"{what}: {','.join(names)} are not consecutive phases in cycle order ({order}); a simulation joins "
            "its phases end to start, so a gap or another order would make the plan jump: give a consecutive "
            "run such as dig,lift,dump, or simulate each phase alone"
        )
    return names


def plan_script(model: ExcavatorModel, result, folder: str | Path | None = None):
    """The motion script a result was planned with (its soil, terrain and truck), checked against its record.

    Where it is looked for, in order: ``result.script`` relative to ``folder`` (the result folder; a library
    query writes its task's ``script.toml`` there), an absolute ``result.script``, then the absolute path the
    provenance records. A file of the current directory is never used for a result folder; only a result in
    memory (``folder`` None) falls back to a relative ``result.script`` as given, the path it was planned from.
    When the provenance records the script's SHA-256, the file found must have it.

    Args:
        model: the machine; result: the :class:`~excavator_pin.cycle.CycleResult`; folder: its result folder.

    Returns:
        The :class:`~excavator_pin.script.MotionScript` (the model's default script when the result names none).

    Raises:
        ExcavatorPinError: the script is not found, or it is not the file the result was planned with.
    """
    from .provenance import file_sha256
    from .script import load_script

    name = str(result.script or "")
    rec = (result.provenance or {}).get("script")
    rec = rec if isinstance(rec, dict) else {}
    recorded = str(rec.get("path") or "")
    if not name and not recorded:
        return load_script(model, None)
    candidates: list[Path] = []
    if name:
        p = Path(name)
        if p.is_absolute():
            candidates.append(p)
        elif folder is not None:
            candidates.append(Path(folder) / p)
    if recorded:
        candidates.append(Path(recorded))
    if name and folder is None and not Path(name).is_absolute():
        candidates.append(Path(name))
    where = f"the result {folder}" if folder is not None else "the result"
    found = next((c for c in candidates if c.is_file()), None)
    if found is None:
        looked = ", ".join(str(c) for c in dict.fromkeys(candidates))
        raise ExcavatorPinError(
            f"{name or recorded}: motion script of {where} not found (looked for {looked}); "
            "the simulation needs the script's soil: put the script back or re-plan"
        )
    sha = rec.get("sha256")
    if sha and file_sha256(found) != sha:
        raise ExcavatorPinError(
            f"{found}: the motion script differs from the one {where} was planned with "
            f"({recorded}, sha256 {sha[:12]}...): its soil or terrain may have changed; restore it or re-plan"
        )
    return load_script(model, found)
