"""The excavator as a planning client: phase dynamics and the paper's Table-1 constraints.

For one phase (dig, lift, dump or return) on M samples of (qa, qa_dot, qa_ddot),
:class:`ExcavatorPhaseClient` evaluates the efforts ``tau_a`` (with derivatives,
including the digging force's and the dig's payload's dependence on the swept
volume along the whole path) and these constraints, each as ratios that must be <= 1:

* ``pressure``: head pressure ``F / A_head <= P_max`` and rod pressure
  ``-F / A_rod <= P_max`` per cylinder (the unloaded side at 0 Pa, so both are
  >= 0 by construction), and ``|swing torque| <= tau_swing_max``;
* ``flow``: each cylinder's pump flow within its valve share, the swing motor
  flow within its pump, and the total pump flow ``sum |A v|`` within Q_max
  (written exactly as the 16 sign combinations of the piecewise-linear sum);
* ``power``: ``sum of max(tau_i qa_dot_i, 0) <= W_max``, exactly as the 15
  non-empty subsets of actuators;
* ``swing_speed``: ``|swing rate| <= max swing speed``;
* ``clearance`` (lift, dump, return): every bucket outline point at least
  ``clearance`` (m) above the terrain (vertical distance). The terrain is fixed
  in the world (:mod:`excavator_pin.terrain`): each point is checked against
  the surface at its world position, i.e. the section ``h(r, swing)`` at the
  sample's swing, with ``dh/dswing`` in the swing column of the gradient.
  During digging the bucket may enter the soil. Only the 8 outline points are
  checked: on uneven terrain a ridge between two of them, or the boom and arm,
  are not;
* ``truck`` (every phase, with a truck): every bucket outline point
  above the truck's box by its clearance while over it (smooth, see
  :mod:`excavator_pin.truck`). Only the 8 outline points are checked;
* ``soil_volume`` (dig): swept volume at the end ``>= Vs_min`` (m^3).

With ``[hydraulics] model = "circuit"`` in ``machine.toml`` (or
``hydraulics="circuit"``), the ``pressure``, ``flow``, ``total_flow`` and
``power`` rows above are replaced by the circuit model's
(:func:`excavator_pin.circuit.circuit_constraints` at the client's work mode):
``pressure`` (main relief on the load-sensing signal, port reliefs, swing
relief), ``flow`` (spool flows, pump flows with confluence and regeneration)
and ``pump_torque`` (the pumps' P-Q hyperbola), with their exact derivatives
in ``tau_a``, ``qa_dot`` and ``qa`` (cushioning). The planner chains them
through ``tau_a(q, q_dot, q_ddot)`` like the Table-1 rows; ``swing_speed`` and
the geometric rows stay. The Table-1 limits of :class:`Limits`
(relief_pressure, max_total_flow, power_limit, flow_scale) do not apply then.
Both hydraulic row sets are built in :mod:`excavator_pin.hydraulicrows`; this
module assembles them with the dynamics and the geometric rows.

In the dig, the soil force and the swept volume depend on the swing too
(through the world-fixed terrain): ``d tau / d swing`` gets the force's direct
swing term, and the path derivative ``dtau_dQ`` and the volume's gradient get
``dVs / dswing``.

The bucket fills during the dig (``dig_fill``, the default): each sample
carries the soil swept so far, ``m = gamma * clip(Vs, 0, capacity)``
(:func:`~excavator_pin.tasks.soil_payload`: the soil's density and the
bucket's heaped capacity, as the lift's payload), at the bucket's soil
centroid. So the dig's pressure check sees the soil already in the bucket, and
at rest the efforts of the dig's last sample equal those of the lift's first
(the bucket out of the soil, the same pose). ``m`` depends on the whole path
through ``Vs``, so its term ``d tau / d m * d m / d Vs`` joins the soil
force's ``d tau / d F * d F / d Vs`` in ``dtau_dQ``; ``d m / d Vs`` is 0
beyond the capacity (a corner, at Vs = capacity, where the soil-volume
constraint holds the dig's end). ``dig_fill=False`` is the paper's dig (soil
force, no payload).

Stroke and swing-angle limits are kept by bounding the spline control points
(see :mod:`excavator_pin.planner`).
"""

from __future__ import annotations

import functools
import logging

import numpy as np

from .circuitspec import circuit_spec
from .errors import ExcavatorPinError
from .hydraulicrows import CIRCUIT_EXTRA, circuit_extra, circuit_flow_bounds, circuit_rows, table1_rows
from .hydraulics import actuator_capacity, cylinder_pressures, pump_flows, total_power
from .limits import Limits
from .model import ExcavatorModel
from .problem import Between, Constraint, Evaluation, _LazyExtra
from .soil import SoilModel, Terrain, TerrainSurface, swept_volume
from .tasks import PhaseTask, digging, dumping, returning, soil_payload
from .truck import Truck, truck_clearance

__all__ = ["ExcavatorPhaseClient", "Limits"]

log = logging.getLogger(__name__)

#: the outline kernel's absent derivative arrays (values only)
_NO_DSTATE, _NO_DPTS = np.zeros((0, 6, 0)), np.zeros((0, 0, 2, 0))


def _truck_between(
    truck: Truck,
    pts: np.ndarray,
    dpts: np.ndarray | None,
    swing: np.ndarray,
    labels: list[str],
    sample_sharp: np.ndarray,
    W: np.ndarray,
    derivatives: bool,
) -> list[Between]:
    """The ``truck`` rows between the samples (:attr:`~excavator_pin.problem.Evaluation.between`).

    The outline points (M, K, 2) in the arm plane and the swing angle (M,) are
    interpolated from the samples with ``W`` (P, M), and the truck clearance is
    evaluated there: the bucket's path over the truck's edge between two
    samples, which the samples alone miss (a peak of several cm between the
    samples of the default lift). Features per outline point: r, z, swing.
    ``dpts`` (M, K, 2, na): the points' derivatives (None for values only).
    ``sample_sharp`` (M, K): the outline points in the truck's blending band at the samples; a row is
    marked sharp (:attr:`~excavator_pin.problem.Between.sharp`) where its point is in the band or one
    of the samples it is interpolated from is.
    """
    M, K = pts.shape[:2]
    P = W.shape[0]
    rz = (W @ pts.reshape(M, 2 * K)).reshape(P, K, 2)
    th = (W @ swing)[:, None]
    c, dc_dr, dc_dz, dc_dth = truck_clearance(truck, rz[..., 0], rz[..., 1], th)
    # in the blending band the clearance varies with the horizontal position: the sharp feature between
    # samples (over the box it is the height above the required level, smooth in time; away from it, 1 m)
    sharp = (dc_dr != 0.0) | (np.broadcast_to(dc_dth, c.shape) != 0.0)
    sharp |= (W != 0.0).astype(np.int8) @ sample_sharp.astype(np.int8) > 0
    if not derivatives:
        return [Between("truck", 1.0 - c, labels=labels, sharp=sharp)]
    if dpts is None:
        raise ExcavatorPinError("truck rows between the samples: derivatives asked of a values-only evaluation")
    d_point = -np.stack([dc_dr, dc_dz, np.broadcast_to(dc_dth, c.shape)], axis=-1)  # (P, K, 3)
    d_feature = np.zeros((M, K, 3, dpts.shape[-1]))
    d_feature[:, :, :2, :] = dpts
    d_feature[:, :, 2, 0] = 1.0  # the swing angle is the first coordinate
    return [Between("truck", 1.0 - c, d_point, d_feature, labels, sharp)]


class ExcavatorPhaseClient:
    """Evaluate one phase of truck loading for the optimiser.

    Args:
        model: the excavator.
        phase: ``"dig"``, ``"lift"``, ``"dump"`` or ``"return"``.
        terrain: the world-fixed ground (for the clearance; the soil model has its own for the dig).
        soil: the soil model (dig only).
        payload: soil mass carried (kg) for lift / dump.
        dump_angles: (alpha_i, alpha_f) bucket angles (rad) for dump.
        limits: constraint limits.
        truck: the truck the bucket must pass above (every phase); None = no truck.
        dig_fill: during the dig the bucket carries the soil swept so far
            (density x volume, capped at the heaped capacity); False = the
            paper's dig without payload.
        hydraulics: ``"table1"`` (the paper's rows) or ``"circuit"`` (the
            circuit model's); None = the model's ``[hydraulics] model``.
        work_mode: the circuit's work mode (``"power"``, ``"heavy"``,
            ``"economy"``); the circuit model only.
    """

    def __init__(
        self,
        model: ExcavatorModel,
        phase: str,
        *,
        terrain: TerrainSurface | None = None,
        soil: SoilModel | None = None,
        payload: float = 0.0,
        dump_angles: tuple[float, float] | None = None,
        limits: Limits | None = None,
        truck: Truck | None = None,
        dig_fill: bool = True,
        hydraulics: str | None = None,
        work_mode: str = "power",
    ):
        self.model = model
        self.truck = truck
        self.phase = phase
        self.terrain = terrain or (soil.terrain if soil is not None else Terrain.flat())
        self.soil = soil
        if phase == "dig" and soil is None:
            raise ExcavatorPinError("the dig phase needs a soil model")
        self.payload = float(payload)
        self.dig_fill = bool(dig_fill)
        self.dump_angles = dump_angles
        self.hydraulics = circuit_spec(model).model if hydraulics is None else hydraulics
        if self.hydraulics not in ("table1", "circuit"):
            raise ExcavatorPinError(f'hydraulics = {hydraulics!r}: expected "table1" or "circuit"')
        self.work_mode = work_mode
        if self.hydraulics == "circuit":
            circuit_spec(model).pump_flow_max(work_mode)  # checks the mode
            given = limits or Limits()
            unused = [n for n in ("relief_pressure", "max_total_flow", "power_limit") if getattr(given, n) is not None]
            unused += ["flow_scale"] if given.flow_scale != 1.0 else []
            if unused:
                log.warning(
                    "constraint limits %s are Table-1 figures: the circuit model (machine.toml [circuit]) ignores them",
                    ", ".join(unused),
                )
        elif limits is not None and limits.reserve != 1.0:
            log.warning(
                "constraint limit reserve = %g applies to the circuit's rows: the Table-1 rows ignore it",
                limits.reserve,
            )
        self.limits = (limits or Limits()).resolved(model)
        self.na = model.na
        self.tau_max = actuator_capacity(model)
        self.q_lower = model.qa_lower
        self.q_upper = model.qa_upper
        self.head = np.array([c.head_area for c in model.cylinders])
        self.rod = np.array([c.rod_area for c in model.cylinders])
        self.flow_share = (
            np.array([model.swing.max_flow, *(c.max_flow for c in model.cylinders)]) * self.limits.flow_scale
        )
        outline = np.asarray(model.bucket.outline, dtype=float)
        self.outline_rel = outline - model.geometry.T  # outline relative to the tip, bucket frame

    def min_duration(self, q0: np.ndarray, q1: np.ndarray) -> float:
        """A lower bound on the duration of any motion from q0 to q1 (s).

        Each actuator's travel needs at least ``|dq| / v_max`` at its flow share,
        and the pumps must deliver at least ``sum A |dq|`` at Q_max (the
        area of the side the pump feeds), since ``integral |q_dot| dt >= |dq|``.
        With the circuit model: each function's pump flow per unit rate is at
        least its area less the largest regenerated share, within its spool
        flow and its pumps' flow, and all functions within all pumps' flow
        (the smoothed flows are never below these, so the bound holds).
        """
        dq = np.asarray(q1, float) - np.asarray(q0, float)
        if self.hydraulics == "circuit":
            area, share, total_flow = circuit_flow_bounds(self.model, self.work_mode, dq)
        else:
            Vr = self.model.swing.volume_per_radian
            area = np.where(dq >= 0, np.concatenate([[Vr], self.head]), np.concatenate([[Vr], self.rod]))
            share, total_flow = self.flow_share, self.limits.max_total_flow
        per = np.abs(dq) * area / share
        per[0] = max(per[0], abs(dq[0]) / self.limits.swing_speed)
        total = float(np.sum(np.abs(dq) * area) / total_flow)
        return max(float(np.max(per)), total)

    # -- task -------------------------------------------------------------------------
    def _task(self, record: dict, swing: np.ndarray, derivatives: bool = True) -> PhaseTask:
        if self.phase == "dig":
            # a filling bucket carries the swept soil as payload: only the overflow surcharges the FEE's wedge
            sm = self.soil.filling(self.model.bucket.capacity) if self.dig_fill else self.soil

            def force(states: np.ndarray):
                if derivatives:
                    Vs, dVs, dVs_dsw = swept_volume(sm.terrain, sm.width, states[:, :2], swing=swing, derivatives=True)
                else:  # the swept volume's derivatives are (M, M) blocks: O(M^2), not wanted without derivatives
                    Vs, dVs, dVs_dsw = swept_volume(sm.terrain, sm.width, states[:, :2], swing=swing), None, None
                F, dF, dF_dVs, dF_dsw = sm.force(states, Vs, swing)
                record.update(Vs=Vs, dVs=dVs, dVs_dsw=dVs_dsw, dF_dVs=dF_dVs, dF_dsw=dF_dsw)
                if self.dig_fill:
                    record["m"], record["dm_dVs"] = soil_payload(Vs, sm.params.gamma, self.model.bucket.capacity)
                return F, dF

            def fill(phi: np.ndarray):  # called after force() on the same samples
                return record["m"], np.zeros_like(record["m"])

            return digging(force, fill if self.dig_fill else None)
        if self.phase == "lift":
            return PhaseTask("lift", payload=self.payload)
        if self.phase == "dump":
            if self.payload <= 0:
                return returning()
            ai, af = self.dump_angles
            return dumping(self.payload, ai, af)
        if self.phase == "return":
            return returning()
        raise ExcavatorPinError(f"unknown phase {self.phase!r}")

    # -- evaluation ---------------------------------------------------------------------
    def evaluate(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, derivatives: bool) -> Evaluation:
        """Efforts and constraints (Table-1 or circuit hydraulics) on (M, 4) samples."""
        model, L = self.model, self.limits
        M = q.shape[0]
        record: dict = {}
        traj = self._task(record, q[:, 0], derivatives).dynamics(model, q, v, a, derivatives=derivatives)
        tau = traj.tau_a
        dtau_dQ = None
        dtau_dq = traj.dtau_dqa
        dVs_dq = None  # (M, M, na): d Vs[m] / d q[j, a]
        if derivatives and self.phase == "dig":
            # the world-fixed terrain makes the force depend on the swing at a fixed bucket state
            dtau_dq = dtau_dq.copy()
            dtau_dq[:, :, 0] += np.einsum("mij,mj->mi", traj.dtau_dforce, record["dF_dsw"])
            g = np.einsum("mij,mj->mi", traj.dtau_dforce, record["dF_dVs"])  # (M, na): d tau[m] / d Vs[m]
            if self.dig_fill:
                g = g + traj.dtau_dpayload * record["dm_dVs"][:, None]
            dVs_dq = np.einsum("mjr,jra->mja", record["dVs"], traj.dstate_dqa[:, 0:2, :])
            dVs_dq[:, :, 0] += record["dVs_dsw"]
            dtau_dQ = g[:, :, None, None] * dVs_dq[:, None, :, :]
        na = self.na
        circ = None  # the circuit's state of this evaluation
        if self.hydraulics == "circuit":
            cons, circ = circuit_rows(model, self.work_mode, L.reserve, q, tau, v, derivatives)
        else:
            cons = table1_rows(model, L, self.head, self.rod, self.flow_share, tau, v)
        d_v = np.zeros((M, 2, na))
        d_v[:, 0, 0], d_v[:, 1, 0] = 1.0 / L.swing_speed, -1.0 / L.swing_speed
        cons.append(
            Constraint(
                "swing_speed",
                np.column_stack([v[:, 0], -v[:, 0]]) / L.swing_speed,
                d_v=d_v,
                labels=["swing +", "swing -"],
            )
        )
        state = traj.bucket_state
        extra = _LazyExtra(
            {
                "bucket_state": state,
                "tip_force": traj.tip_force,
                "payload": traj.payload,
            }
        )
        # clearance of the bucket outline (not while digging)
        pts, dpts = self._outline(state, traj.dstate_dqa if derivatives else None)
        h, slope, h_sw = self.terrain.section(pts[..., 0], q[:, 0:1])  # at each sample's swing
        clear = pts[..., 1] - h  # (M, K)
        extra["clearance"] = clear
        if self.phase != "dig":
            ratio = 1.0 - (clear - L.clearance)
            d_q = None
            if derivatives:
                d_q = -(dpts[:, :, 1, :] - slope[:, :, None] * dpts[:, :, 0, :])
                d_q[:, :, 0] += h_sw
            cons.append(
                Constraint(
                    "clearance",
                    ratio,
                    d_q=d_q,
                    labels=[f"outline point {j}" for j in range(clear.shape[1])],
                    unit="m",
                )
            )
        else:
            if L.max_dig_depth is not None:  # the grade: depth below the surface, -clear, at most max_dig_depth
                d_q = None
                if derivatives:
                    d_q = (slope[:, :, None] * dpts[:, :, 0, :] - dpts[:, :, 1, :]) / L.max_dig_depth
                    d_q[:, :, 0] += h_sw / L.max_dig_depth
                labels = [f"outline point {j} below the surface" for j in range(clear.shape[1])]
                cons.append(
                    Constraint(
                        "dig_depth", -clear / L.max_dig_depth, d_q=d_q, labels=labels, unit="m", scale=L.max_dig_depth
                    )
                )
            Vs = record["Vs"]
            extra["swept_volume"] = Vs
            d_Q = None
            if derivatives:
                d_Q = (-dVs_dq[-1] / L.min_volume)[None]
            cons.append(
                Constraint("soil_volume", np.array([2.0 - Vs[-1] / L.min_volume]), d_Q=d_Q, labels=["swept volume"])
            )
        between = None
        if self.truck is not None:  # in every phase, the dig included (the truck is not dug)
            c, dc_dr, dc_dz, dc_dth = truck_clearance(self.truck, pts[..., 0], pts[..., 1], q[:, 0:1])
            extra["truck_clearance"] = c
            d_q = None
            if derivatives:
                d_q = -(dc_dr[..., None] * dpts[:, :, 0, :] + dc_dz[..., None] * dpts[:, :, 1, :])
                d_q[:, :, 0] -= dc_dth
            labels = [f"outline point {j} over the truck" for j in range(c.shape[1])]
            cons.append(Constraint("truck", 1.0 - c, d_q=d_q, labels=labels, unit="m"))
            sharp = (dc_dr != 0.0) | (np.broadcast_to(dc_dth, c.shape) != 0.0)  # in the truck's blending band
            between = functools.partial(_truck_between, self.truck, pts, dpts, q[:, 0], labels, sharp)
        if circ is None:  # Table 1: the unloaded side at 0 Pa, flows A v, power sum max(tau v, 0)
            p_head, p_rod = cylinder_pressures(model, tau[:, 1:])
            extra.update(p_head=p_head, p_rod=p_rod, flow=pump_flows(model, v), power_total=total_power(tau, v))
        else:  # the circuit's chamber pressures (back-pressure, friction), pump flows and pump power,
            # from its state record, built when first read (the optimiser reads the rows only)
            extra.defer(CIRCUIT_EXTRA, functools.partial(circuit_extra, circ))
        extra["power"] = tau * v
        return Evaluation(
            tau=tau,
            dtau_dq=dtau_dq,
            dtau_dv=traj.dtau_dqa_dot,
            dtau_da=traj.dtau_dqa_ddot,
            dtau_dQ=dtau_dQ,
            constraints=cons,
            extra=extra,
            between=between,
        )

    def _outline(self, state: np.ndarray, dstate: np.ndarray | None):
        """Outline points (M, K, 2) in the arm plane and d/dqa (M, K, 2, na), in one compiled pass
        (:mod:`excavator_pin.kernels.clearance`; the numbers of :meth:`_outline_numpy` bit for bit)."""
        from .kernels import clearance as kc

        phi = state[:, 2]
        c, s = np.cos(phi), np.sin(phi)  # numpy's
        M, K = state.shape[0], self.outline_rel.shape[0]
        pts = np.empty((M, K, 2))
        if dstate is None:
            kc.get()[3](state, c, s, self.outline_rel, _NO_DSTATE, False, pts, _NO_DPTS)
            return pts, None
        dpts = np.empty((M, K, 2, dstate.shape[2]))
        kc.get()[3](state, c, s, self.outline_rel, dstate, True, pts, dpts)
        return pts, dpts

    def _outline_numpy(self, state: np.ndarray, dstate: np.ndarray | None):
        """:meth:`_outline` by numpy (the compiled pass's reference)."""
        phi = state[:, 2]
        c, s = np.cos(phi), np.sin(phi)
        o = self.outline_rel  # (K, 2)
        rx = c[:, None] * o[None, :, 0] - s[:, None] * o[None, :, 1]
        rz = s[:, None] * o[None, :, 0] + c[:, None] * o[None, :, 1]
        pts = np.stack([state[:, None, 0] + rx, state[:, None, 1] + rz], axis=2)
        if dstate is None:
            return pts, None
        drot = np.stack([-rz, rx], axis=2)  # d(R o)/d phi
        dpts = dstate[:, None, 0:2, :] + drot[:, :, :, None] * dstate[:, None, None, 2, :]
        return pts, dpts
