"""Dynamic hydraulics for the forward simulation: chamber pressures with oil compressibility, valve orifices, pumps.

The steady-state circuit (:mod:`excavator_pin.circuit`) gives the planner its rows; this module is its
time-domain counterpart for :mod:`excavator_pin.simulate`, with the parameters of
:mod:`excavator_pin.circuitspec` plus a few of its own (:class:`ValveParameters`). Per sample (all
functions vectorised over leading sample dimensions, SI units: Pa, m^3, m^3/s, m, rad):

* **Chambers.** Each cylinder chamber holds a pressure state,
  ``dp/dt = beta / V(s) (Q_in - A s_dot)`` (head) and ``beta / V(s) (Q_in + A_r s_dot)`` (rod), with
  ``V_head = V_dead + A_h s``, ``V_rod = V_dead + A_r (S - s)``, ``V_dead = dead_fraction A S + hose_volume``.
  The swing motor's two ports likewise, ``V = swing_port_volume``, motor flow ``V_r omega`` (V_r the
  displacement per radian of the swing, gear included), leakage ``G_l (p_A - p_B)``.
* **Valves.** One 4-way spool per function, opening ``u`` in [-1, 1] (extension / port A positive). The
  meter-in orifice (pump line -> inlet chamber) is pressure-compensated: ``Q = Cd a_in |u| r(min(p_s - p_in,
  dp_c))`` with ``r(x) = sqrt(2 / rho) x / (x^2 + eps^2)^(1/4)`` (= sqrt(2 x / rho) away from 0, linear
  through it; x floored at 0 smoothly: the load-holding check valve). ``a_in`` makes ``u = 1`` pass the
  function's ``spool_flow`` from the pumps (arm in and boom lower: their regeneration valves add their
  flow to it, below). The meter-out orifice
  (outlet chamber -> tank at ``return_pressure``) is ``Q = Cd a_out |u| r(p_out - p_ret)``, ``a_out`` the
  orifice that gives the circuit's ``meter_out_loss`` law ``k Q^2`` when fully open; divided by
  ``sqrt(1 + cushion_factor c(s))`` in the end-of-stroke cushion zone.
* **Regeneration** (the shares ``rho`` of ``[circuit] regeneration``, ``regen_cutoff``, ``regen_loss``). Arm in: a
  passage of the spool with a check valve from the rod to the head, ``Q_g = Cd a_g u_+ gate r_c(p_r - p_h)``,
  compensated (``r_c`` the orifice root of the drop limited to ``regen_loss``, with the sign of the drop: no flow
  uphill), ``a_g`` sized to pass ``rho A_r / A_h`` of the inlet flow at full opening, so at any opening and load the
  rod gives ``rho`` of its flow to the head and the pump ``(A_h - rho A_r) v`` (the planner's flow). While it
  regenerates, the rod return to tank passes a differential valve, open by
  ``(1 + tanh((p_r - p_h - regen_loss) / regen_band)) / 2``, that holds the rod ``regen_loss`` above the head (what
  the passage needs: the rod must be above the head for oil to flow into it, so
  ``p_h = (F_h + regen_loss A_r) / (A_h - A_r)``, as in the planner's steady state). The cut valve,
  ``gate = (1 - tanh((p_0 - regen_cutoff) / w)) / 2``, senses the load as the head pressure without regeneration,
  ``p_0 = p_h - (p_r - p_ret) A_r / A_h`` (the planner's gate variable; a pilot on the head pressure alone hunts,
  since the regeneration itself raises the head pressure past the cut-off); above it the passage shuts and the return
  opens fully. Boom lower: a compensated check passage from the head to the rod, ``rho`` of the rod's inflow at full
  opening, no cut-off (it flows while the boom's weight holds the head above the rod, as in the planner).
* **Make-up and reliefs.** Anti-cavitation check valves from tank to every chamber and port,
  ``Q = G_mk softplus(-p)``; port reliefs on every cylinder chamber (``port_relief``), swing reliefs on both
  motor ports (``swing_relief``), the main relief on the pump line (``main_relief``), each a linear override
  ``Q = G_r softplus(p - p_set)`` (softplus of width ``valve_eps``) with ``G_r`` = one pump's flow per
  ``relief_override`` Pa.
* **Pumps.** One supply line per pump (volume ``pump_line_volume`` each, a pressure state); a function
  draws its meter-in flow from the lines of its pumps (``pumps``, the confluence), each share through its own
  compensated orifice: a merged function in the proportion ``f0 : 1 - f0`` the caller gives (the simulation:
  the plan's balanced routing at that time, as :mod:`excavator_pin.circuit` routes the demands), else equally.
  Each pump's load-sensing regulator delivers
  ``Q_j = Q_lim clip(1/2 + (p_LS,j + ls_margin - p_j) / reg_band, 0, 1)``, ``Q_lim = min(q_max, W / (p_1 +
  p_2))`` (total horsepower control: equal displacements under the shared torque limit, ``W`` of
  :meth:`~excavator_pin.circuitspec.CircuitSpec.hydraulic_power_limit`), ``p_LS,j`` the highest inlet
  pressure of the open sections it feeds.
* **Flow sharing** (:mod:`excavator_pin.flowsharing`, :func:`~excavator_pin.flowsharing.valve_sharing`),
  the machine's ``[circuit] sharing`` on each pump line, i.e. what happens when the sections ask for more
  than the pump gives. ``"priority"``: pre-compensated sections (each compensator on its own inlet, as
  above: the line pressure falls until the flow balances, so the highest load loses its flow first) behind
  priority valves: while a rank of ``priority`` lacks its compensator's drop, every lower rank's flow is
  throttled by ``clip((p_s - p_LS,rank - dp_c + b) / b, 0, 1)`` (``b`` = ``priority_band``) and the line
  pressure rises until the rank is served (default: the swing-priority valve). With ``priority = []`` this is
  the plain pre-compensated circuit (the simulator before the flow sharing, in which a swing accelerating at
  its relief starved behind a light arm in). ``"proportional"``: post-compensated (flow sharing, LUDV) —
  every section's metering drop is ``min(p_s - max(p_in, p_LS), dp_c)`` with ``p_LS`` the line's highest
  load, so all slow alike. A line that is not saturated is untouched by either (every drop at ``dp_c``, every
  throttle open).

Simplifications (stated in docs/circuit.md, "Forward simulation"): the confluence split is imposed (not
the outcome of the valves' pressures); the regeneration passages ideally compensated (their share exact);
compensators ideal and instantaneous; spool dynamics neglected (the opening is the controller's output);
the meter-out area follows the spool opening in proportion; no engine droop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .circuitspec import FUNCTIONS, CircuitSpec
from .flowsharing import priority_levels, valve_sharing
from .specs import ExcavatorModel

__all__ = ["Circuit", "ValveParameters", "orifice_root", "smooth_pos", "softplus"]


@dataclass(frozen=True)
class ValveParameters:
    """The simulation's own hydraulic parameters (SI units), beyond :class:`~excavator_pin.circuitspec.CircuitSpec`.

    Attributes:
        bulk_modulus: effective bulk modulus of oil with hoses and entrained air, Pa; 1.0e9 (mineral oil alone
            1.5-1.8e9; hoses and air bring the effective value to 0.7-1.2e9).
        density: oil density, kg/m^3; 860.
        cd: orifice discharge coefficient; 0.65.
        dead_fraction: chamber dead volume as a fraction of its full-stroke volume; 0.1.
        hose_volume: oil between valve and each chamber, m^3; 1.0e-3.
        swing_port_volume: oil in each swing motor port and its lines, m^3; 3.0e-3.
        pump_line_volume: oil in the pump lines up to the valve sections, m^3; 3.0e-3.
        comp_fraction: compensator setting as a fraction of the LS margin; 0.8.
        reg_band: pressure band of the pump regulator (full to zero displacement), Pa; 0.5e6.
        relief_override: pressure rise above a relief's setting at which it passes one pump's flow, Pa; 1.0e6.
        makeup_drop: pressure below tank at which a make-up valve passes one pump's flow, Pa; 0.1e6.
        dp_eps: smoothing of the orifice law near dp = 0 (and of the compensator's floors), Pa; 0.05e6.
        valve_eps: width of the reliefs' and make-up valves' opening (softplus, exponential tails), Pa; 0.02e6.
        priority_band: pressure shortfall of a higher-priority section's compensator drop over which the priority
            valve closes the lower ranks' flow, Pa; 0.1e6 (:func:`~excavator_pin.flowsharing.valve_sharing`).
        regen_width: half-width of the regeneration cut valve's step, as a fraction of ``regen_cutoff``; 0.05
            (the planner's gate width).
        regen_band: pressure band over which the rod return's differential valve opens above ``regen_loss`` of
            rod-over-head pressure while the arm regenerates, Pa; 0.05e6.
    """

    bulk_modulus: float = 1.0e9
    density: float = 860.0
    cd: float = 0.65
    dead_fraction: float = 0.1
    hose_volume: float = 1.0e-3
    swing_port_volume: float = 3.0e-3
    pump_line_volume: float = 3.0e-3
    comp_fraction: float = 0.8
    reg_band: float = 0.5e6
    relief_override: float = 1.0e6
    makeup_drop: float = 0.1e6
    dp_eps: float = 0.05e6
    valve_eps: float = 0.02e6
    priority_band: float = 0.1e6
    regen_width: float = 0.05
    regen_band: float = 0.05e6


def smooth_pos(x: np.ndarray, eps: float) -> np.ndarray:
    """Smooth ``max(x, 0)``: ``(x + sqrt(x^2 + eps^2)) / 2`` (at most ``eps / 2`` high, at x = 0)."""
    return 0.5 * (x + np.sqrt(x * x + eps * eps))


def softplus(x: np.ndarray, eps: float) -> np.ndarray:
    """``eps log(1 + exp(x / eps))``: smooth ``max(x, 0)`` with exponential tails (``eps log 2`` high at 0)."""
    return eps * np.logaddexp(0.0, x / eps)


def _smin(a: np.ndarray, b: np.ndarray, eps: float) -> np.ndarray:
    return 0.5 * (a + b - np.sqrt((a - b) ** 2 + eps * eps))


def orifice_root(dp: np.ndarray, rho: float, eps: float) -> np.ndarray:
    """``sqrt(2 dp / rho)`` smoothed through dp = 0: ``sqrt(2 / rho) dp / (dp^2 + eps^2)^(1/4)`` (signed, m/s)."""
    return math.sqrt(2.0 / rho) * dp / (dp * dp + eps * eps) ** 0.25


class Circuit:
    """The dynamic circuit of one model: sizes of every orifice, chamber and relief (see the module docstring).

    Args:
        model: the machine.
        spec: its circuit parameters (:func:`~excavator_pin.circuitspec.circuit_spec`).
        params: the simulation's own parameters.
        mode: the work mode (pump speed and torque limit).
        sharing: ``"proportional"`` or ``"priority"``, overriding the circuit's ``[circuit] sharing``; None =
            the circuit's.
    """

    def __init__(
        self,
        model: ExcavatorModel,
        spec: CircuitSpec,
        params: ValveParameters,
        mode: str = "power",
        sharing: str | None = None,
    ):
        self.spec, self.par, self.mode = spec, params, mode
        self.sharing = spec.sharing if sharing is None else sharing
        #: "post" (flow-sharing compensators) for proportional sharing, "pre" (own-load) with priority valves
        self.compensation = "post" if self.sharing == "proportional" else "pre"
        lev = priority_levels(spec, self.sharing)
        rank = {f: int(lev[i]) for i, f in enumerate(FUNCTIONS)}
        #: rank of each meter-in section (swing A, swing B, extensions, retractions) in the flow sharing
        self.levels = np.array(
            [rank["swing"], rank["swing"]]
            + [rank[f] for f in ("boom_raise", "arm_in", "bucket_curl")]
            + [rank[f] for f in ("boom_lower", "arm_out", "bucket_dump")]
        )
        cyl = model.cylinders
        self.Ah = np.array([c.head_area for c in cyl])
        self.Ar = np.array([c.rod_area for c in cyl])
        self.S = np.array([c.stroke for c in cyl])
        self.V0h = params.dead_fraction * self.Ah * self.S + params.hose_volume
        self.V0r = params.dead_fraction * self.Ar * self.S + params.hose_volume
        self.Vr = float(model.swing.volume_per_radian)
        self.comp_dp = params.comp_fraction * spec.ls_margin
        unit = params.cd * math.sqrt(2.0 * self.comp_dp / params.density)  # flow per m^2 at the compensator drop
        ext, ret = ("boom_raise", "arm_in", "bucket_curl"), ("boom_lower", "arm_out", "bucket_dump")
        #: regeneration shares of the extensions (arm in: rod -> head) and retractions (boom lower: head -> rod)
        self.rho_ext = np.array([spec.regeneration[f] for f in ext])
        self.rho_ret = np.array([spec.regeneration[f] for f in ret])
        q_ext = np.array([spec.spool_flow[f] for f in ext])
        q_ret = np.array([spec.spool_flow[f] for f in ret])
        #: inlet-chamber flow at full opening (m^3/s), extension and retraction: the spool's pump flow plus the
        #: regeneration share (the planner's steady state below the cut-off)
        self.cap_ext = q_ext / (1.0 - self.rho_ext * self.Ar / self.Ah)
        self.cap_ret = q_ret / (1.0 - self.rho_ret)
        self.cap_swing = spec.spool_flow["swing"]
        # the meter-in orifices pass the spool's pump flow; the regeneration valve adds its own
        self.a_in_ext, self.a_in_ret, self.a_in_swing = q_ext / unit, q_ret / unit, self.cap_swing / unit
        #: fully open meter-out orifice: rho Q^2 / (2 cd^2 a^2) = k Q^2
        self.a_out = math.sqrt(params.density / (2.0 * spec.meter_out_k)) / params.cd
        self._regen_sizes(spec, params)
        q1 = model.hydraulics.pump_flow
        self.g_relief = q1 / params.relief_override
        self.g_makeup = q1 / params.makeup_drop
        eta = spec.eta_motor
        self.g_leak = (1.0 / eta - 1.0) * self.Vr * model.swing.max_speed / (0.5 * spec.swing_relief)
        self.q_pump_max = spec.pump_flow_max(mode)
        self.w_max = spec.hydraulic_power_limit(mode)
        # confluence: each function's meter-in flow drawn in equal shares from its pumps' lines
        n = spec.pump_count

        def share(f: str) -> np.ndarray:
            row = np.zeros(n)
            row[list(spec.pumps[f])] = 1.0 / len(spec.pumps[f])
            return row

        self.share_ext = np.array([share(f) for f in ext])
        self.share_ret = np.array([share(f) for f in ret])
        self.share_swing = np.array([share("swing"), share("swing")])
        self.conf_ext = np.array([len(spec.pumps[f]) > 1 for f in ext])
        self.conf_ret = np.array([len(spec.pumps[f]) > 1 for f in ret])

    def _regen_sizes(self, spec: CircuitSpec, par: ValveParameters) -> None:
        """Orifices of the regeneration valves (see the module docstring, "Regeneration")."""
        c = par.cd * math.sqrt(2.0 / par.density)
        #: the regeneration passages' compensated drop (``regen_loss``, floored at ``dp_eps``), Pa
        self.regen_dp = max(spec.regen_loss, par.dp_eps)
        #: regenerated flow at full opening (m^3/s): arm in rod -> head, rho A_r / A_h of the inlet flow;
        #: boom lower head -> rod, rho of the rod's inflow
        self.q_reg_ext = self.rho_ext * self.Ar / self.Ah * self.cap_ext
        self.q_reg_ret = self.rho_ret * self.cap_ret
        root = c * math.sqrt(self.regen_dp)
        self.a_reg_ext, self.a_reg_ret = self.q_reg_ext / root, self.q_reg_ret / root
        self.regen_cutoff = spec.regen_cutoff
        self.regen_width = par.regen_width * spec.regen_cutoff

    def inlet_capacity(self, gate_ext, gate_ret) -> tuple[np.ndarray, np.ndarray]:
        """Inlet-chamber flow at full opening (m^3/s), extension and retraction (..., 3), with the
        regeneration passages open by ``gate_ext`` and ``gate_ret`` (..., 3) in [0, 1] (1: ``cap_ext``, ``cap_ret``)."""
        q_e = self.a_in_ext * self.par.cd * math.sqrt(2.0 * self.comp_dp / self.par.density)
        q_r = self.a_in_ret * self.par.cd * math.sqrt(2.0 * self.comp_dp / self.par.density)
        return q_e + np.asarray(gate_ext) * self.q_reg_ext, q_r + np.asarray(gate_ret) * self.q_reg_ret

    def regen_gate(self, p_h: np.ndarray, p_r: np.ndarray) -> np.ndarray:
        """The regeneration cut valve's opening (..., 3) at chamber pressures ``p_h``, ``p_r`` (Pa).

        The valve senses the cylinder's load as the head pressure it would take without regeneration,
        ``p_0 = p_h - (p_r - p_ret) A_r / A_h`` (a pilot on both chambers in the cylinder's area ratio: the
        planner's gate variable), so it does not hunt when the regeneration raises the head pressure; 1 below
        ``regen_cutoff``, 0 above, a tanh step of half-width ``regen_width x regen_cutoff``; 0 where a
        cylinder has no extension regeneration.
        """
        p0 = p_h - (p_r - self.spec.return_pressure) * self.Ar / self.Ah
        g = 0.5 * (1.0 - np.tanh((p0 - self.regen_cutoff) / self.regen_width))
        return np.where(self.rho_ext > 0, g, 0.0)

    def check(self, dp: np.ndarray) -> np.ndarray:
        """A check valve's orifice root (m/s): ``root(dp)`` times a logistic step of ``dp`` (width ``valve_eps``),
        so the flow has the sign of the drop (it never flows uphill: ``Q dp >= 0``) and closes within a few
        ``valve_eps`` of reverse drop."""
        ev = self.par.valve_eps
        return self.root(dp) * 0.5 * (1.0 + np.tanh(dp / (2.0 * ev)))

    def _compensated(self, dp: np.ndarray) -> np.ndarray:
        """The regeneration compensator: the drop ``dp`` (Pa) limited to ``regen_dp``, smoothly and with the sign of
        ``dp`` (``dp / (1 + smooth_pos(dp - regen_dp) / regen_dp)``)."""
        d = self.regen_dp
        return dp / (1.0 + smooth_pos(dp - d, self.par.dp_eps) / d)

    # -- pieces ---------------------------------------------------------------------------------
    def root(self, dp: np.ndarray) -> np.ndarray:
        """The smoothed orifice root of pressure drops ``dp`` (Pa), m/s."""
        return orifice_root(dp, self.par.density, self.par.dp_eps)

    def cushion(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cushion factors ``1 / sqrt(1 + k_c c)`` on the outlet area near the far end (extension, retraction)."""
        sp = self.spec
        if sp.cushion_length <= 0:
            one = np.ones_like(s)
            return one, one
        Lc = sp.cushion_length * self.S
        c_ext = np.clip((s - (self.S - Lc)) / Lc, 0.0, 1.0)
        c_ret = np.clip((Lc - s) / Lc, 0.0, 1.0)
        return 1.0 / np.sqrt(1.0 + sp.cushion_factor * c_ext), 1.0 / np.sqrt(1.0 + sp.cushion_factor * c_ret)

    def shares(self, f0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-line shares (..., k, n) of the extension, retraction and swing sections' meter-in flow.

        ``f0`` (...) is the fraction of the merged (two-pump) functions' flow drawn from pump 1's line (the
        plan's balanced routing); None: equal shares.
        """
        if f0 is None or self.share_ext.shape[1] != 2:
            return self.share_ext, self.share_ret, self.share_swing
        f = np.clip(np.asarray(f0, float), 0.0, 1.0)[..., None, None]
        split = np.concatenate([f, 1.0 - f], axis=-1)  # (..., 1, 2)

        def mix(base: np.ndarray, conf: np.ndarray) -> np.ndarray:
            return np.where(conf[:, None], split, base)

        return mix(self.share_ext, self.conf_ext), mix(self.share_ret, self.conf_ret), self.share_swing

    def flows(self, s, p_h, p_r, p_a, p_b, p_s, u, f0=None) -> dict:
        """Every valve, relief and pump flow for strokes, pressures and spool openings.

        Args:
            s: (..., 3) strokes (m); p_h, p_r: (..., 3) chamber pressures (Pa); p_a, p_b: (...) swing ports (Pa);
            p_s: (..., n) pump lines (Pa); u: (..., 4) spool openings, swing first, in [-1, 1].
            f0: (...) fraction of the merged functions' flow from pump 1's line (:meth:`shares`); None = 1/2.

        Returns:
            dict of arrays (m^3/s unless noted): ``q_head``, ``q_rod`` (..., 3) net valve + make-up + relief
            flow into each chamber; ``q_a``, ``q_b`` into the swing ports; ``q_in`` (..., 4) meter-in flow of
            each function; ``q_line`` (..., n) meter-in flow drawn from each pump line; ``q_pump`` (..., n),
            ``q_main`` (..., n) (main relief of each line), ``q_port`` (..., 6), ``q_swing_relief`` (..., 2);
            ``p_ls`` (..., n) (Pa) each pump's load-sensing signal; ``throttle`` (..., 8, n) the priority valves'
            factor on each meter-in section (swing A, B, extensions, retractions) on each line (1: open).
        """
        sp, eps = self.spec, self.par.dp_eps
        ev = self.par.valve_eps
        sh_e, sh_r, sh_s = self.shares(f0)
        uc = u[..., 1:]
        ue, ur = np.maximum(uc, 0.0), np.maximum(-uc, 0.0)
        ce, cr = self.cushion(s)
        p_ret = sp.return_pressure
        cd = self.par.cd
        w = u[..., 0]
        wa, wb = np.maximum(w, 0.0), np.maximum(-w, 0.0)
        # total horsepower control: equal displacement, (p_1 + p_2) Q_j <= W; each pump's LS regulator below it
        psum = np.maximum(p_s.sum(axis=-1, keepdims=True), 1e5)
        q_lim = np.minimum(self.q_pump_max, self.w_max / psum)
        # the sections (..., 8): swing A, B, extensions, retractions; which lines each draws from (..., 8, n)
        p_ab = np.stack([p_a, p_b], axis=-1)
        a_s = self.a_in_swing * np.stack([wa, wb], axis=-1)
        a_e, a_r = self.a_in_ext * ue, self.a_in_ret * ur
        p_in = np.concatenate([p_ab, p_h, p_r], axis=-1)
        lead = p_in.shape[:-1]
        share = np.concatenate([np.broadcast_to(x, (*lead, *x.shape[-2:])) for x in (sh_s, sh_e, sh_r)], axis=-2)
        fed = share > 1e-3
        # how open each section is, for the load-sensing signals (|u| = 1 % -> 0.5: a closed one sets no load)
        uu = np.concatenate([np.stack([wa, wb], axis=-1), ue, ur], axis=-1)
        active = uu * uu / (uu * uu + 1e-4)
        # each pump's LS signal: the highest inlet pressure of the open sections it feeds
        p_ls = np.max(np.where(fed, np.maximum(active * p_in, 0.0)[..., None], 0.0), axis=-2)  # (..., n)
        # flow sharing (flowsharing.valve_sharing): pre- or post-compensated sections, priority valves between ranks
        drop, throttle = valve_sharing(
            p_s, p_in, active, fed, self.levels, self.comp_dp, self.par.priority_band, self.compensation
        )
        area = np.concatenate([a[..., None] for a in (a_s, a_e, a_r)], axis=-2) * share
        q_sec = cd * area * self.root(smooth_pos(_smin(drop, self.comp_dp, eps), eps)) * throttle
        q_ab, q_in_e, q_in_r = (
            q_sec[..., :2, :].sum(axis=-1),
            q_sec[..., 2:5, :].sum(axis=-1),
            q_sec[..., 5:, :].sum(axis=-1),
        )
        q_line = q_sec.sum(axis=-2)
        # cylinders: extension P->head, rod->T; retraction P->rod, head->T
        # regeneration: arm in rod -> head below the cut-off (the rod return throttled meanwhile); boom lower
        # head -> rod through its check valve
        gate = self.regen_gate(p_h, p_r)
        dpg = self.regen_dp
        q_reg_e = cd * self.a_reg_ext * ue * gate * self.check(self._compensated(p_r - p_h))
        q_reg_r = cd * self.a_reg_ret * ur * self.check(self._compensated(p_h - p_r))
        # the rod return's differential valve holds the rod regen_loss above the head while regenerating
        hold = 0.5 * (1.0 + np.tanh((p_r - p_h - dpg) / self.par.regen_band))
        thr = 1.0 - gate * (1.0 - hold)
        q_out_r = cd * self.a_out * ue * ce * thr * self.root(p_r - p_ret)  # rod -> tank while extending
        q_out_h = cd * self.a_out * ur * cr * self.root(p_h - p_ret)  # head -> tank while retracting
        rel_h = self.g_relief * softplus(p_h - sp.port_relief, ev)
        rel_r = self.g_relief * softplus(p_r - sp.port_relief, ev)
        mk_h = self.g_makeup * softplus(-p_h, ev)
        mk_r = self.g_makeup * softplus(-p_r, ev)
        q_head = q_in_e - q_out_h - rel_h + mk_h + q_reg_e - q_reg_r
        q_rod = q_in_r - q_out_r - rel_r + mk_r - q_reg_e + q_reg_r
        # swing: port A drives omega > 0
        qa_in, qb_in = q_ab[..., 0], q_ab[..., 1]
        qb_out = cd * self.a_out * wa * self.root(p_b - p_ret)
        qa_out = cd * self.a_out * wb * self.root(p_a - p_ret)
        rel_a = self.g_relief * softplus(p_a - sp.swing_relief, ev)
        rel_b = self.g_relief * softplus(p_b - sp.swing_relief, ev)
        leak = self.g_leak * (p_a - p_b)
        q_a = qa_in - qa_out - rel_a + self.g_makeup * softplus(-p_a, ev) - leak
        q_b = qb_in - qb_out - rel_b + self.g_makeup * softplus(-p_b, ev) + leak
        q_pump = q_lim * np.clip(0.5 + (p_ls + sp.ls_margin - p_s) / self.par.reg_band, 0.0, 1.0)
        q_main = self.g_relief * softplus(p_s - sp.main_relief, ev)
        q_in = np.concatenate([(qa_in + qb_in)[..., None], q_in_e + q_in_r], axis=-1)
        return {
            "q_head": q_head,
            "q_rod": q_rod,
            "q_a": q_a,
            "q_b": q_b,
            "q_in": q_in,
            "q_line": q_line,
            "q_pump": q_pump,
            "q_main": q_main,
            "q_port": np.concatenate([rel_h, rel_r], axis=-1),
            "q_swing_relief": np.stack([rel_a, rel_b], axis=-1),
            "p_ls": p_ls,
            "throttle": throttle,
            "q_regen": q_reg_e + q_reg_r,
            "q_regen_ext": q_reg_e,
            "q_regen_ret": q_reg_r,
            "regen_gate": gate,
        }

    def pressure_rates(self, s, s_dot, omega, p_h, p_r, p_a, p_b, p_s, fl: dict) -> tuple:
        """``dp/dt`` of the chambers, swing ports and pump line (Pa/s) from :meth:`flows`' result ``fl``."""
        beta = self.par.bulk_modulus
        Vh = self.V0h + self.Ah * s
        Vr = self.V0r + self.Ar * (self.S - s)
        dph = beta / Vh * (fl["q_head"] - self.Ah * s_dot)
        dpr = beta / Vr * (fl["q_rod"] + self.Ar * s_dot)
        Vp = self.par.swing_port_volume
        dpa = beta / Vp * (fl["q_a"] - self.Vr * omega)
        dpb = beta / Vp * (fl["q_b"] + self.Vr * omega)
        dps = beta / self.par.pump_line_volume * (fl["q_pump"] - fl["q_line"] - fl["q_main"])
        return dph, dpr, dpa, dpb, dps

    def efforts(self, p_h, p_r, p_a, p_b, v) -> np.ndarray:
        """Actuator efforts on the mechanism (..., 4): swing ``(p_A - p_B) V_r`` and cylinder
        ``p_h A_h - p_r A_r``, each minus the circuit's friction at the rates ``v`` (..., 4)."""
        sp = self.spec
        tau = np.empty(np.shape(v))
        w = v[..., 0]
        tau[..., 0] = (p_a - p_b) * self.Vr - (sp.swing_coulomb * np.tanh(w / 0.02) + sp.swing_viscous * w)
        vc = v[..., 1:]
        fc = sp.coulomb
        fs = sp.stribeck_ratio * fc
        vs = sp.stribeck_velocity
        fric = (fc + (fs - fc) * np.exp(-((vc / vs) ** 2))) * np.tanh(vc / (0.5 * vs)) + sp.viscous * vc
        tau[..., 1:] = p_h * self.Ah - p_r * self.Ar - fric
        return tau
