"""The circuit model's numpy reference: :class:`~excavator_pin._dual.Dual` arithmetic vectorised over the
samples (the three cylinders at once as (M, 3) arrays, the functions as (M, 7)).

The model is described in :mod:`excavator_pin.circuit`; the planner's calls go through the compiled twin
(:mod:`excavator_pin.kernels.circuit`), which is tested against :func:`_evaluate` / :func:`_rows` here
(:func:`excavator_pin.circuit._reference_evaluation`). The smoothing constants are defined here and
re-exported by :mod:`excavator_pin.circuit`. Units: SI.
"""

from __future__ import annotations

import itertools

import numpy as np

from ._dual import Dual, pos, sabs, smax, stacked_variables, step, variables
from .circuitspec import FUNCTIONS, CircuitSpec
from .specs import ExcavatorModel

V_EPS = 1e-3  #: m/s, smoothing of the cylinder velocity's sign (the blend of the two directions)
Q_EPS = 1e-4  #: m/s, smoothing of max(v, 0) in the flows
W_EPS = 1e-4  #: rad/s, smoothing of |omega| in the swing flow
W_DIR = 1e-3  #: rad/s, smoothing of the swing rate's sign (driving or braking)
P_EPS = 0.1e6  #: Pa, smoothing of the pressure floors and of |dp|
LSE_SCALE = 0.1e6  #: Pa, scale of the smooth maximum of the pump pressure
_NIN = 12  # derivative channels: tau_a (4), qa_dot (4), qa (4)
_EXT = ("boom_raise", "arm_in", "bucket_curl")
_RET = ("boom_lower", "arm_out", "bucket_dump")


def _friction(spec: CircuitSpec, v: Dual) -> Dual:
    """Stribeck friction of the three cylinders, v: (M, 3) rates."""
    fc = spec.coulomb
    fs = spec.stribeck_ratio * fc
    vs = spec.stribeck_velocity
    return (fc + (fs - fc) * (-((v / vs).sq())).exp()) * (v / (0.5 * vs)).tanh() + spec.viscous * v


def _where(mask: np.ndarray, a: Dual, b: Dual) -> Dual:
    """Per column: a where mask (c,) else b (values and gradients)."""
    v = np.where(mask, a.v, b.v)
    return Dual(v, None if a.g is None else np.where(mask[:, None], a.g, b.g))


#: derivative channels of cylinder i's (effort, rate, stroke) among the 12: row i
_CYL_COLS = np.array([[1 + i, 5 + i, 9 + i] for i in range(3)])
_SWING_COLS = np.array([0, 4])


def _embed_cyl(d: Dual) -> Dual:
    """A per-cylinder quantity (M, 3) with 3 local channels -> the 12 channels."""
    if d.g is None:
        return d
    g = np.zeros((*d.v.shape, _NIN))
    g[:, np.arange(3)[:, None], _CYL_COLS] = d.g
    return Dual(d.v, g)


def _embed_swing(d: Dual) -> Dual:
    """A swing quantity (M,) with 2 local channels -> the 12 channels (as a column (M, 1))."""
    g = None
    if d.g is not None:
        g = np.zeros((d.v.shape[0], 1, _NIN))
        g[:, 0, _SWING_COLS] = d.g
    return Dual(d.v[:, None], g)


def _cat(ds: list[Dual], axis: int = 1) -> Dual:
    g = None if ds[0].g is None else np.concatenate([d.g for d in ds], axis=axis)
    return Dual(np.concatenate([d.v for d in ds], axis=axis), g)


def _interleave(ext: Dual, ret: Dual) -> Dual:
    """(M, 3) extension and retraction quantities -> (M, 6) in the order of FUNCTIONS' cylinder functions."""
    M = ext.v.shape[0]
    v = np.stack([ext.v, ret.v], axis=2).reshape(M, 6)
    g = None if ext.g is None else np.stack([ext.g, ret.g], axis=2).reshape(M, 6, _NIN)
    return Dual(v, g)


def _evaluate(model: ExcavatorModel, spec: CircuitSpec, tau, v, q, mode: str, derivatives: bool = True) -> dict:
    """The circuit quantities as :class:`Dual` (derivatives w.r.t. tau_a, qa_dot, qa; values only when
    ``derivatives`` is False).

    The three cylinders are computed at once, as (M, 3) arrays with 3 derivative channels each (a
    cylinder depends on its own effort, rate and stroke only), the swing with 2; both are embedded into
    the 12 (tau_a, qa_dot, qa) where the pumps combine them. Per function (``FUNCTIONS`` order) the
    quantities are (M, 7), per cylinder (M, 3).
    """
    M = tau.shape[0]
    k, kc = spec.meter_out_k, spec.cushion_factor
    p_ret, dpr = spec.return_pressure, spec.regen_loss
    cyls = model.cylinders
    Ah = np.array([c.head_area for c in cyls])
    Ar = np.array([c.rod_area for c in cyls])
    qs = q[:, 1:] if q is not None else np.zeros((M, 3))
    Fi, vel, si = stacked_variables(np.stack([tau[:, 1:], v[:, 1:], qs]), derivatives)
    zero = Dual.const(0.0, vel)
    fric = _friction(spec, vel)
    Fh = Fi + fric
    vp, vn = pos(vel, Q_EPS), pos(-vel, Q_EPS)
    sig = step(vel, V_EPS)
    if q is not None and spec.cushion_length > 0:
        S = np.array([c.stroke for c in cyls])
        Lc = spec.cushion_length * S
        c_ext = step(si - (S - 0.5 * Lc), 0.25 * Lc)
        c_ret = step(0.5 * Lc - si, 0.25 * Lc)
    else:
        c_ext = c_ret = zero
    # extension: head is the inlet, rod the outlet
    b_ext = p_ret + k * (1.0 + kc * c_ext) * (Ar * vp).sq()
    rho = np.array([spec.regeneration[f] for f in _EXT])
    regen = rho > 0
    if np.any(regen):
        p_h0 = (Fh + b_ext * Ar) / Ah
        # gate gamma in [0, 1]: open, the rod must sit dpr above the head for its oil to pass into it (the valve
        # throttles the rod's return to tank), p_r = (1 - gamma) b + gamma (p_h + dpr); a share rho of it regenerates
        gate = step(spec.regen_cutoff - p_h0, 0.05 * spec.regen_cutoff)
        p_out_ext = (1.0 - gate) * b_ext + gate * dpr  # the rod side relative to the head's, before adding p_h gamma
        p_h_regen = (Fh + p_out_ext * Ar) / (Ah - gate * Ar)
        g = _where(regen, rho * gate, zero)
        p_h_raw = _where(regen, p_h_regen, (Fh + b_ext * Ar) / Ah)
    else:
        g = zero
        p_h_raw = (Fh + b_ext * Ar) / Ah
    p_h_ext = smax(p_h_raw, 0.0, P_EPS)
    p_r_ext = (p_h_ext * Ah - Fh) / Ar
    ext = {
        "flow": (Ah - g * Ar) * vp,
        "regen": g * Ar * vp,
        "tank": (1.0 - g) * Ar * vp,
        "p_out": p_r_ext,
        "p_in": p_h_ext,
    }
    # retraction: rod is the inlet, head the outlet
    b_ret = p_ret + k * (1.0 + kc * c_ret) * (Ah * vn).sq()
    p_r_ret = smax((b_ret * Ah - Fh) / Ar, 0.0, P_EPS)
    p_h_ret = (Fh + p_r_ret * Ar) / Ah
    rho = np.array([spec.regeneration[f] for f in _RET])
    g = rho * step(p_h_ret - p_r_ret - dpr, 0.5e6) if np.any(rho > 0) else zero
    ret = {
        "flow": (1.0 - g) * Ar * vn,
        "regen": g * Ar * vn,
        "tank": Ah * vn - g * Ar * vn,
        "p_out": p_h_ret,
        "p_in": p_r_ret,
    }
    p_head = sig * p_h_ext + (1.0 - sig) * p_h_ret
    p_rod = sig * p_r_ext + (1.0 - sig) * p_r_ret
    p_main = sig * p_h_ext + (1.0 - sig) * p_r_ret
    # swing motor
    sw = model.swing
    Vr = sw.volume_per_radian
    Ts, w = variables(np.column_stack([tau[:, 0], v[:, 0]]), 0, 2, derivatives)
    wzero = Dual.const(0.0, w)
    fric_sw = spec.swing_coulomb * (w / 0.02).tanh() + spec.swing_viscous * w
    dp = (Ts + fric_sw) / Vr
    q_sw = Vr * sabs(w, W_EPS) / spec.eta_motor
    b_sw = p_ret + k * q_sw.sq()
    high = b_sw + sabs(dp, P_EPS)
    # the pump feeds the motor at the high port while it drives, at the back-pressure while it brakes
    # (the brake valve / port relief on the outlet then holds |dp|)
    drive = b_sw + pos(dp * (w / (w.sq() + W_DIR**2).sqrt()), P_EPS)
    swing = {"flow": q_sw, "regen": wzero, "tank": q_sw, "p_out": b_sw, "p_in": drive}
    out: dict = {
        key: _cat([_interleave(_embed_cyl(ext[key]), _embed_cyl(ret[key])), _embed_swing(swing[key])]) for key in ext
    }
    out["fric"] = _cat([_embed_swing(fric_sw), _embed_cyl(fric)])
    out.update(
        p_head=_embed_cyl(p_head),
        p_rod=_embed_cyl(p_rod),
        p_main=_embed_cyl(p_main),
        swing_dp=_embed_swing(dp)[:, 0],
        swing_high=_embed_swing(high)[:, 0],
    )
    # pumps: load-sensing pressure per pump (smooth max over the functions it feeds)
    q_act = 0.05 * model.hydraulics.pump_flow
    margin = spec.ls_margin
    Q = out["flow"]
    a = Q.sq() / (Q.sq() + q_act**2)
    terms = a * (out["p_in"] + margin)  # (M, 7)
    pump_p = []
    for j in range(spec.pump_count):
        idx = [i for i, f in enumerate(FUNCTIONS) if j in spec.pumps[f]]
        pump_p.append(_lse_columns(margin, terms, idx))
    out["pump_p"] = pump_p
    return out


def _lse_columns(const: float, terms: Dual, idx: list[int]) -> Dual:
    """:func:`~excavator_pin._dual.lse_max` of ``const`` and the columns ``idx`` of ``terms`` (M, F)."""
    M = terms.v.shape[0]
    vals = np.concatenate([np.full((1, M), float(const)), terms.v[:, idx].T])
    m = vals.max(axis=0)
    w = np.exp((vals - m) / LSE_SCALE)
    tot = w.sum(axis=0)
    val = m + LSE_SCALE * np.log(tot)
    if terms.g is None:
        return Dual(val, None)
    wt = w[1:] / tot  # the constant's gradient is zero
    g = wt[0][:, None] * terms.g[:, idx[0]]
    for r, i in enumerate(idx[1:], start=1):
        g = g + wt[r][:, None] * terms.g[:, i]
    return Dual(val, g)


def _subsets(n: int) -> list[tuple[int, ...]]:
    return [s for r in range(1, n + 1) for s in itertools.combinations(range(n), r)]


def _row_layout(model: ExcavatorModel, spec: CircuitSpec) -> tuple[list[str], list[str]]:
    """The row names and kinds of :func:`circuit_constraints` (in its order)."""
    names = [f"{c.name} inlet + LS margin (main relief)" for c in model.cylinders]
    for c in model.cylinders:
        names += [f"{c.name} head (port relief)", f"{c.name} rod (port relief)"]
    names.append("swing high port (swing relief)")
    kinds = ["pressure"] * len(names)
    names += [f"{f} spool flow" for f in FUNCTIONS]
    kinds += ["flow"] * len(FUNCTIONS)
    for kind in ("flow", "torque"):
        for S in _subsets(spec.pump_count):
            names.append(("pump " if len(S) == 1 else "pumps ") + "+".join(str(j + 1) for j in S) + f" {kind}")
            kinds.append(kind)
    return names, kinds


def _rows(model: ExcavatorModel, spec: CircuitSpec, ev: dict, mode: str) -> tuple[Dual, list[str], list[str]]:
    """The constraint rows as one :class:`Dual` (M, K), with their names and kinds."""
    M = ev["p_main"].v.shape[0]
    parts = [(ev["p_main"] + spec.ls_margin) / spec.main_relief]
    head, rod = ev["p_head"] / spec.port_relief, ev["p_rod"] / spec.port_relief
    hv = np.stack([head.v, rod.v], axis=2).reshape(M, 6)
    hg = None if head.g is None else np.stack([head.g, rod.g], axis=2).reshape(M, 6, _NIN)
    parts.append(Dual(hv, hg))
    parts.append((ev["swing_high"] / spec.swing_relief)[:, None])
    parts.append(ev["flow"] / np.array([spec.spool_flow[f] for f in FUNCTIONS]))
    qmax, W = spec.pump_flow_max(mode), spec.hydraulic_power_limit(mode)
    psum = sum(ev["pump_p"][1:], ev["pump_p"][0])
    flow = ev["flow"]
    demands = []
    for S in _subsets(spec.pump_count):
        d = Dual.const(0.0, psum)
        for i, f in enumerate(FUNCTIONS):
            if set(spec.pumps[f]) <= set(S):
                d = d + flow[:, i]
        demands.append((S, d))
    parts += [(d / (len(S) * qmax))[:, None] for S, d in demands]
    parts += [(psum * d / (len(S) * W))[:, None] for S, d in demands]
    names, kinds = _row_layout(model, spec)
    return _cat(parts), names, kinds
