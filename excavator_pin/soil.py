"""Soil-tool interaction: digging geometry, swept volume, the modified FEE force.

Units: m, m^3, rad, kg/m^3, Pa, N. The soil parameters, their presets and
soil files are :mod:`excavator_pin.soilparams` (re-exported here). The digging
geometry lives in the arm plane (the x-z plane of the upper structure): x
forward from the swing axis, z up from the ground plane of the machine. The
ground is fixed in the world (:mod:`excavator_pin.terrain`, re-exported
here): the geometry uses its section in the arm plane at the bucket's
actual swing angle, ``h(x, swing)``, and the derivatives include the swing
dependence (give ``swing`` to :func:`swept_volume` and
:meth:`SoilModel.force` to get them). Without a swing, swing 0 is assumed.
The FEE is planar: the surface's slope across the arm plane is not part of
it.

Digging convention. The bucket is dragged toward the machine (travel in -x),
teeth first. The *blade* is the cutting-edge plate, the line from the tooth tip
to the lip of the bucket outline. With the bucket angle phi (C->tip from the
horizontal, see :mod:`excavator_pin.kinematics`)::

          z
          ^        lip
          |       /
          |      /  blade (tip -> lip), rake angle rho measured from the
          |     /   horizontal pointing away from the machine (+x):
          |    / rho          rho = phi + psi_blade
          |   *-------> +x    (psi_blade: blade direction in the bucket frame)
          |  tip   <--- travel (toward the machine)

Geometry Gamma = (d, w, alpha, rho, Vs) (paper Fig. 4):

* ``d``: vertical depth of the tip below the terrain surface (m, > 0 in soil);
* ``w``: bucket width (m);
* ``alpha``: terrain slope angle of the section, ``atan(-dh/dx)``, positive
  when the surface rises toward the machine (in the direction of travel);
* ``rho``: rake angle above;
* ``Vs``: swept volume (m^3): the area between the terrain surface and the tip
  path over the part of the path below the surface, times ``w``
  (``A = integral of d (-dx)`` along the path, trapezoidal on the samples: the
  travel toward the machine sweeps soil, motion away from it gives it back,
  so sensor noise on x averages out instead of accumulating).

Force (paper eq. 19-23, modified Fundamental Earthmoving Equation of Luengo,
Singh & Cannon 1998)::

    f_s = d^2 w gamma g N_w + c w d N_c + Vs gamma g N_q

acting on the bucket tip at the angle delta to the blade normal, resisting the
motion: ``F = f_s (sin(rho + delta), -cos(rho + delta))`` in (x, z) (N). The
force is multiplied by a smooth engagement factor that goes from 0 at d = 0 to
1 at d >= ``engage_depth`` (0.02 m), so it is zero with the tip out of the
soil and continuous when it enters.

The soil in the bucket and the surcharge (counted once). Reece's FEE (Reece
1964, "The fundamental equation of earth-moving mechanics"; McKyes, *Soil
Cutting and Tillage*, 1985, ch. 4; derived step by step for a flat blade in
sloped soil in Wagner 2025, arXiv:2505.19330) is the limit equilibrium of the
failure wedge ahead of the blade: the blade, the failure plane from the tip to the
surface and the free surface between them. Its surcharge q is a load on that
free surface, carried by the wedge: the wedge's equilibrium sends part of it
into the failure plane (the ground) and the rest onto the blade, which is the
``q d N_q`` term. Luengo, Singh & Cannon (1998) replaced ``q d`` by the weight
of the swept volume, ``Vs gamma g``, to account for the soil the bucket has
collected (paper eq. 19), and the paper carries no payload in its dig: there
the ``Vs`` term *is* the soil in the bucket, reaching the bucket through the
wedge. A dig whose bucket carries the swept soil as a payload
(:func:`~excavator_pin.tasks.soil_payload`, weight at the soil centroid) may
not also put that soil on the wedge: the free-body diagram of the collected
soil then has two supports, each holding its whole weight (the bucket, and the
wedge through ``N_q``), which is twice its weight. Soil resting on the bucket's
floor and back is not on the wedge's free surface; what the wedge carries is
the soil that cannot enter the bucket, the swept volume beyond its heaped
capacity, heaped ahead of the lip and pushed along as ahead of a dozer blade
(the case the surcharge was written for). So :attr:`SoilModel.bucket_capacity`
(:meth:`SoilModel.filling`): None (the default) = the paper's modified FEE, the
whole swept volume surcharges the wedge, for a dig without payload; a volume
(m^3) = the bucket holds the swept soil up to it as payload, and only
``max(Vs - capacity, 0)`` surcharges the wedge. Either way each kilogram of
swept soil is counted once. The split is an idealisation: in a real bucket
the soil at the mouth rests partly on the wedge, and soil may heap ahead of
the lip before the bucket is full; the FEE has no term that tells these apart.

Admissible range: the FEE's denominators are ``sin(beta + phi + rho + delta)``;
``rho`` is clipped to [``rho_min``, pi - beta - phi - delta - ``rho_margin``]
(5 deg and 10 deg) for the magnitude so it never divides by zero, and the wedge
factor ``cot beta - tan alpha`` is floored at 0. Parameters outside the
physical range raise :class:`SoilError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .soilparams import PRESETS, SOIL_FILE_KEYS, SoilParameters, load_soil  # noqa: F401  (re-exported)
from .terrain import SoilError, Terrain, TerrainGrid, TerrainSurface, terrain_from_dict

__all__ = [
    "GRAVITY",
    "PRESETS",
    "DiggingGeometry",
    "SoilError",
    "SoilModel",
    "SoilParameters",
    "Terrain",
    "TerrainGrid",
    "TerrainSurface",
    "fee_force",
    "load_soil",
    "swept_volume",
    "terrain_from_dict",
]

GRAVITY = 9.81  # m/s^2


def swept_volume(
    terrain: TerrainSurface,
    width: float,
    tip: np.ndarray,
    *,
    swing: np.ndarray | float | None = None,
    derivatives: bool = False,
) -> np.ndarray | tuple[np.ndarray, ...]:
    """Cumulative swept volume along a tip path (paper Fig. 4 and 7).

    ``V_k = w * sum_{j < k} (d_j + d_{j+1}) / 2 * (x_j - x_{j+1})`` with
    ``d = max(0, depth)``: the area between the surface and the part of the path
    below it, times the width, for travel toward the machine (-x). The depth
    ``d_j = h(x_j, swing_j) - z_j`` is measured from the world-fixed terrain at
    each sample's swing angle.

    Args:
        terrain: the ground.
        width: bucket width w (m).
        tip: (N, 2) tip path (x, z) in the arm plane (m), in time order.
        swing: (N,) swing angle of each sample (rad), or one angle; None = 0.
        derivatives: also return the derivatives.

    Returns:
        (N,) swept volume so far (m^3); with derivatives also (N, N, 2)
        ``dV[k] / dtip[j]`` (lower triangular in k, j) and, when ``swing`` is
        given, (N, N) ``dV[k] / dswing[j]`` (m^3/rad) as a third element.
    """
    tip = np.asarray(tip, dtype=float)
    N = len(tip)
    th = np.broadcast_to(np.asarray(0.0 if swing is None else swing, dtype=float), (N,))
    h, slope, h_th = terrain.section(tip[:, 0], th)
    raw = h - tip[:, 1]
    d = np.maximum(raw, 0.0)
    dx = np.diff(tip[:, 0])
    back = -dx  # travel toward the machine
    inc = 0.5 * (d[:-1] + d[1:]) * back
    V = width * np.concatenate([[0.0], np.cumsum(inc)])
    if not derivatives:
        return V
    inside = raw > 0
    dd = np.stack([np.where(inside, slope, 0.0), np.where(inside, -1.0, 0.0), np.where(inside, h_th, 0.0)], 1)
    dinc = np.zeros((N - 1, N, 3))  # d inc_j / d (x_i, z_i, swing_i)
    j = np.arange(N - 1)
    dinc[j, j] = 0.5 * dd[:-1] * back[:, None]
    dinc[j, j + 1] = 0.5 * dd[1:] * back[:, None]
    dinc[j, j, 0] += 0.5 * (d[:-1] + d[1:])
    dinc[j, j + 1, 0] -= 0.5 * (d[:-1] + d[1:])
    dV = width * np.concatenate([np.zeros((1, N, 3)), np.cumsum(dinc, axis=0)], axis=0)
    if swing is None:
        return V, dV[..., :2]
    return V, dV[..., :2], dV[..., 2]


# --------------------------------------------------------------------------
# FEE
# --------------------------------------------------------------------------
RHO_MIN = math.radians(5.0)
RHO_MARGIN = math.radians(10.0)


def _rho_cap(p: SoilParameters) -> float:
    return math.pi - p.beta - p.phi - p.delta - RHO_MARGIN


def fee_force(
    params: SoilParameters,
    d: np.ndarray,
    w: np.ndarray,
    alpha: np.ndarray,
    rho: np.ndarray,
    Vs: np.ndarray,
    *,
    derivatives: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Magnitude of the modified FEE force, vectorised.

    ``f_s = d^2 w gamma g N_w + c w d N_c + Vs gamma g N_q`` (N) with the
    factors of paper eq. 20-23, written with
    ``cos x + sin x cot(beta + phi) = sin(beta + phi + x) / sin(beta + phi)``.
    ``rho`` is clipped to the admissible range and the wedge factor
    ``cot beta - tan alpha`` floored at 0, so the result is finite everywhere.

    Args:
        params: soil parameters.
        d: tip depth below the surface (m), clipped at 0.
        w: bucket width (m).
        alpha: terrain slope (rad).
        rho: rake angle (rad).
        Vs: swept volume (m^3), clipped at 0.
        derivatives: also return the derivatives.

    Returns:
        f_s (N), broadcast shape; with derivatives also an array of shape
        (..., 5): d f_s / d (d, w, alpha, rho, Vs).
    """
    p = params
    d, w, alpha, rho, Vs = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (d, w, alpha, rho, Vs)))
    d = np.maximum(d, 0.0)
    vs_pos = Vs > 0
    Vs = np.maximum(Vs, 0.0)  # soil given back by travel away from the machine never pulls the bucket
    cap = _rho_cap(p)
    rho_c = np.clip(rho, RHO_MIN, cap)
    rho_free = (rho > RHO_MIN) & (rho < cap)
    bp = p.beta + p.phi
    S = math.sin(bp)
    D = np.sin(bp + rho_c + p.delta) / S
    dD = np.where(rho_free, np.cos(bp + rho_c + p.delta) / S, 0.0)
    wedge_raw = 1.0 / math.tan(p.beta) - np.tan(alpha)
    wedge = np.maximum(wedge_raw, 0.0)
    dwedge = np.where(wedge_raw > 0, -1.0 / np.cos(alpha) ** 2, 0.0)
    surf = np.sin(bp + alpha) / S
    dsurf = np.cos(bp + alpha) / S
    Nw = wedge * surf / (2.0 * D)
    Nc = (1.0 + 1.0 / (math.tan(p.beta) * math.tan(bp))) / D
    Nq = surf / D
    gg = p.gamma * GRAVITY
    f = d * d * w * gg * Nw + p.c * w * d * Nc + Vs * gg * Nq
    if not derivatives:
        return f
    dNw_da = (dwedge * surf + wedge * dsurf) / (2.0 * D)
    dNq_da = dsurf / D
    dNw_dr, dNc_dr, dNq_dr = -Nw * dD / D, -Nc * dD / D, -Nq * dD / D
    df = np.stack(
        [
            np.where(d > 0, 2 * d * w * gg * Nw + p.c * w * Nc, 0.0),
            d * d * gg * Nw + p.c * d * Nc,
            d * d * w * gg * dNw_da + Vs * gg * dNq_da,
            d * d * w * gg * dNw_dr + p.c * w * d * dNc_dr + Vs * gg * dNq_dr,
            np.where(vs_pos, gg * Nq, 0.0),
        ],
        axis=-1,
    )
    return f, df


@dataclass
class DiggingGeometry:
    """Gamma = (d, w, alpha, rho, Vs) along N samples, and their derivatives.

    Attributes:
        d, alpha, rho, Vs: (N,) depth (m), terrain slope (rad), rake angle (rad),
            swept volume (m^3).
        w: bucket width (m).
        dd_dstate, dalpha_dstate, drho_dstate: (N, 6) derivatives with respect to
            the bucket state (x, z, phi, x_dot, z_dot, phi_dot).
        dd_dswing, dalpha_dswing: (N,) derivatives with respect to the swing
            angle (m/rad, 1) through the world-fixed terrain (rho does not
            depend on it).
    """

    d: np.ndarray
    w: float
    alpha: np.ndarray
    rho: np.ndarray
    Vs: np.ndarray
    dd_dstate: np.ndarray
    dalpha_dstate: np.ndarray
    drho_dstate: np.ndarray
    dd_dswing: np.ndarray
    dalpha_dswing: np.ndarray


@dataclass(frozen=True)
class SoilModel:
    """Soil force on the bucket tip: FEE parameters, terrain and bucket geometry.

    Attributes:
        params: the soil parameters.
        terrain: the ground surface (world-fixed).
        width: bucket width w (m).
        blade_angle: angle psi of the blade (tip -> lip) in the bucket frame (rad),
            so that rho = phi + psi.
        engage_depth: depth (m) over which the force ramps up smoothly from 0.
        bucket_capacity: None = the paper's modified FEE: the whole swept volume
            surcharges the failure wedge (the soil in the bucket acts through
            ``N_q``; the dig carries no payload). A volume (m^3, the bucket's
            heaped capacity): the bucket holds the swept soil up to it as a
            payload, so only the swept volume beyond it, heaped ahead of the
            bucket, surcharges the wedge (``max(Vs - capacity, 0)``); see the
            module docstring. Use :meth:`filling`.
    """

    params: SoilParameters
    terrain: TerrainSurface
    width: float
    blade_angle: float
    engage_depth: float = 0.02
    bucket_capacity: float | None = None

    def __post_init__(self) -> None:
        cap = self.bucket_capacity
        if cap is not None and not (isinstance(cap, (int, float)) and math.isfinite(cap) and cap > 0):
            raise SoilError(f"soil model: bucket_capacity must be None or a volume > 0 m3, got {cap!r}")

    def filling(self, capacity: float) -> SoilModel:
        """This soil model for a dig whose bucket carries the swept soil as payload.

        Args:
            capacity: the bucket's heaped capacity (m^3), the volume it holds
                (the cap of :func:`~excavator_pin.tasks.soil_payload`).

        Returns:
            A copy with :attr:`bucket_capacity` = ``capacity``: the swept soil up
            to it is the payload's, only the rest surcharges the failure wedge.
        """
        return replace(self, bucket_capacity=float(capacity))

    def surcharge_volume(self, Vs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The swept volume that surcharges the failure wedge, and its derivative.

        Args:
            Vs: (N,) swept volumes (m^3).

        Returns:
            (the surcharge volume (N,) in m^3, d it / d Vs (N,)): ``Vs`` and 1
            for the paper's model; with a :attr:`bucket_capacity`,
            ``Vs - capacity`` and 1 where that is > 0, else 0 and 0 (the FEE
            clips a negative surcharge volume to 0).
        """
        Vs = np.asarray(Vs, dtype=float)
        if self.bucket_capacity is None:
            return Vs, np.ones(Vs.shape)
        over = Vs - self.bucket_capacity
        return np.maximum(over, 0.0), (over > 0).astype(float)

    @classmethod
    def for_bucket(cls, params: SoilParameters, terrain: TerrainSurface, bucket) -> SoilModel:
        """Build from a :class:`~excavator_pin.model.BucketSpec` (outline: tip first, lip second)."""
        o = np.asarray(bucket.outline, dtype=float)
        u = o[1] - o[0]
        return cls(params, terrain, float(bucket.width), math.atan2(u[1], u[0]))

    def geometry(self, states: np.ndarray, Vs: np.ndarray, swing: np.ndarray | float | None = None) -> DiggingGeometry:
        """Gamma along bucket states (N, 6) with swept volumes (N,) at swing angles (N,) or one (rad; None = 0)."""
        S = np.atleast_2d(np.asarray(states, dtype=float))
        N = S.shape[0]
        th = np.broadcast_to(np.asarray(0.0 if swing is None else swing, dtype=float), (N,))
        h, slope, h_th, h_rr, h_rth = self.terrain.section(S[:, 0], th, second=True)
        d = h - S[:, 1]
        alpha = np.arctan(-slope)
        k = -1.0 / (1.0 + slope * slope)  # d alpha / d slope
        dd = np.zeros((N, 6))
        dd[:, 0], dd[:, 1] = slope, -1.0
        da = np.zeros((N, 6))
        da[:, 0] = k * h_rr
        rho = S[:, 2] + self.blade_angle
        rho = rho - 2 * np.pi * np.round((rho - 0.5 * np.pi) / (2 * np.pi))
        dr = np.zeros((N, 6))
        dr[:, 2] = 1.0
        Vs = np.asarray(Vs, float).reshape(N)
        return DiggingGeometry(d, self.width, alpha, rho, Vs, dd, da, dr, np.asarray(h_th, float), k * h_rth)

    def force(self, states: np.ndarray, Vs: np.ndarray, swing: np.ndarray | float | None = None):
        """Tip force in the arm plane and its derivatives.

        Args:
            states: (N, 6) bucket states (x, z, phi, x_dot, z_dot, phi_dot).
            Vs: (N,) swept volumes (m^3); the part that surcharges the failure
                wedge is :meth:`surcharge_volume` of it.
            swing: (N,) swing angles or one (rad); None = 0.

        Returns:
            F (N, 2) in N, d F / d state (N, 2, 6) and d F / d Vs (N, 2); when
            ``swing`` is given also d F / d swing (N, 2) in N/rad.
        """
        g = self.geometry(states, Vs, swing)
        Vq, dVq = self.surcharge_volume(g.Vs)
        f, df = fee_force(self.params, g.d, g.w, g.alpha, g.rho, Vq, derivatives=True)
        s = np.clip(g.d / self.engage_depth, 0.0, 1.0)
        e = s * s * (3 - 2 * s)
        de = np.where((g.d > 0) & (g.d < self.engage_depth), 6 * s * (1 - s) / self.engage_depth, 0.0)
        mag = e * f
        dmag_dd, dmag_da = e * df[:, 0] + de * f, e * df[:, 2]
        dmag_dstate = (
            dmag_dd[:, None] * g.dd_dstate
            + dmag_da[:, None] * g.dalpha_dstate
            + (e * df[:, 3])[:, None] * g.drho_dstate
        )
        ang = g.rho + self.params.delta
        u = np.stack([np.sin(ang), -np.cos(ang)], axis=1)
        du = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        F = mag[:, None] * u
        dF = u[:, :, None] * dmag_dstate[:, None, :] + (mag[:, None] * du)[:, :, None] * g.drho_dstate[:, None, :]
        dF_dVs = (e * df[:, 4] * dVq)[:, None] * u
        if swing is None:
            return F, dF, dF_dVs
        return F, dF, dF_dVs, (dmag_dd * g.dd_dswing + dmag_da * g.dalpha_dswing)[:, None] * u

    def force_function(self, Vs: np.ndarray, swing: np.ndarray | float | None = None):
        """A :data:`~excavator_pin.dynamics.ForceFunction` with the swept volumes held fixed.

        Args:
            Vs: (N,) swept volume per sample (m^3), e.g. from :func:`swept_volume`
                on the planned path; its own dependence on the path is not
                part of the returned derivative.
            swing: (N,) swing angle per sample or one (rad; None = 0), held
                fixed too: the force's swing dependence (:meth:`force` with a
                swing) is not part of the state derivative either.
        """
        Vs = np.asarray(Vs, dtype=float)

        def fn(states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            F, dF = self.force(states, Vs, swing)[:2]
            return F, dF

        return fn

    def path_force(self, states: np.ndarray, swing: np.ndarray | float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Tip force along a dig path with the swept volume accumulated from its start.

        Args:
            states: (N, 6) bucket states.
            swing: (N,) swing angles or one (rad); None = 0.

        Returns:
            (F (N, 2) in N, Vs (N,) in m^3).
        """
        S = np.atleast_2d(np.asarray(states, dtype=float))
        Vs = swept_volume(self.terrain, self.width, S[:, :2], swing=swing)
        return self.force(S, Vs, swing)[0], Vs
