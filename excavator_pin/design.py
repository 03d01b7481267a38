"""Design checks of a loaded model: holding capacity, transmission angles, four-bar toggle, forces at relief.

:func:`design_checks` answers what a designer (or a brochure reader) asks of a
front, from the model alone (SI units; forces N, angles reported in degrees):

* **Holding capacity.** The static cylinder forces with a full bucket (heaped
  capacity x the machine's soil density) over the whole stroke box at zero swing,
  by the package's projected inverse dynamics (zero velocity and acceleration:
  statics through Pinocchio's ``rnea``), against what each cylinder gives at the
  main relief pressure (head side pushing, rod side pulling). A 9^3 grid, then a
  bounded local search from the worst point of each cylinder.
* **Transmission angles** (the angle between a cylinder or link and the lever it
  drives, at the pin; 90 deg is ideal, 20 .. 160 deg the usual guideline) over
  each cylinder's stroke, from Pinocchio's forward kinematics of the closed tree:
  boom cylinder / lever A-E, arm cylinder / lever B-Q, bucket cylinder / side
  link, side link / H-link (at J), H-link / bucket lever C-G (at G).
* **Four-bar toggle margin.** The smallest angle of the side link / H-link and
  H-link / bucket lever pairs from a dead centre (0 or 180 deg) over the bucket
  stroke, and how far (m) the bucket cylinder could go past each end of its stroke
  before the linkage toggles or cannot close (closed form on the model's pins).
* **Forces at relief** (ISO 6015 style, the figures brochures print): bucket
  digging force = bucket cylinder push at relief x ``ds/dbeta`` / |C-tip|, arm
  crowd force = arm cylinder push x ``ds/dalpha`` / (|B-C| + |C-tip|), each the
  largest over its stroke, with ``ds/dangle`` from the loop closure (``Phi``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
import pinocchio as pin

from .closure import Phi, close_loops
from .dynamics import inverse_dynamics, inverse_dynamics_trajectory
from .errors import ModelError
from .model import ExcavatorModel

__all__ = ["AngleRange", "DesignChecks", "HoldingCheck", "ToggleCheck", "design_checks"]

GUIDELINE_DEG = (20.0, 160.0)


@dataclass
class HoldingCheck:
    """Static holding of one cylinder with a full bucket, at its worst point of the stroke box.

    Attributes:
        cylinder: boom, arm or bucket; direction: ``"push"`` or ``"pull"``.
        needed: force needed (N, magnitude); available: force at relief on that side (N).
        ratio: needed / available (> 1: it cannot hold).
        strokes: (3,) boom, arm, bucket strokes there (m); tip: (2,) tip x, z there (m).
    """

    cylinder: str
    direction: str
    needed: float
    available: float
    ratio: float
    strokes: list[float]
    tip: list[float]

    @property
    def ok(self) -> bool:
        """True when the cylinder holds the load at relief."""
        return self.ratio <= 1.0


@dataclass
class AngleRange:
    """The range of one transmission angle over a stroke (deg).

    Attributes:
        name: short key; what: the two members; cylinder: the stroke swept.
        min_deg, max_deg: the range; guideline: (low, high) deg or None (information only).
    """

    name: str
    what: str
    cylinder: str
    min_deg: float
    max_deg: float
    guideline: tuple[float, float] | None = GUIDELINE_DEG

    @property
    def ok(self) -> bool:
        """Inside the guideline (always True without one)."""
        g = self.guideline
        return g is None or (self.min_deg >= g[0] and self.max_deg <= g[1])


@dataclass
class ToggleCheck:
    """The bucket four-bar's distance from toggle.

    Attributes:
        margin_deg: smallest angle from a dead centre (0 or 180 deg) of the side link / H-link
            and H-link / bucket lever pairs over the stroke.
        at_stroke: bucket stroke (m) where it occurs.
        retract_margin, extend_margin: how far (m) the cylinder could go past L_min / L_max before the
            linkage toggles or cannot close (``inf`` if not within one more stroke).
        stroke: the bucket stroke (m).
    """

    margin_deg: float
    at_stroke: float
    retract_margin: float
    extend_margin: float
    stroke: float


@dataclass
class DesignChecks:
    """All design checks of a model (see the module docstring).

    Attributes:
        payload: full-bucket soil mass used for holding (kg); relief: main relief (Pa).
        holding: one :class:`HoldingCheck` per cylinder.
        transmission: the :class:`AngleRange` list.
        toggle: the :class:`ToggleCheck`.
        bucket_digging_force, arm_crowd_force: at relief, largest over the stroke (N).
        warnings: the checks that fail, one line each.
    """

    payload: float
    relief: float
    holding: list[HoldingCheck]
    transmission: list[AngleRange]
    toggle: ToggleCheck
    bucket_digging_force: float
    arm_crowd_force: float
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-serialisable dict (SI units, angles in degrees as the field names say)."""
        d = asdict(self)
        for h, src in zip(d["holding"], self.holding):
            h["ok"] = src.ok
        for t, src in zip(d["transmission"], self.transmission):
            t["ok"] = src.ok
        return d

    def lines(self) -> list[str]:
        """The printable report, one line per check."""
        out = [
            f"design checks (full bucket {self.payload:,.0f} kg, relief {self.relief / 1e6:.1f} MPa):",
        ]
        for h in self.holding:
            flag = "ok" if h.ok else "CANNOT HOLD"
            out.append(
                f"  holding  {h.cylinder:<6} {h.direction} {h.needed / 1e3:,.0f} kN needed of "
                f"{h.available / 1e3:,.0f} kN ({100 * h.ratio:.0f} %) at strokes "
                f"[{', '.join(f'{s:.3f}' for s in h.strokes)}] m, tip ({h.tip[0]:.2f}, {h.tip[1]:.2f}) m  {flag}"
            )
        for t in self.transmission:
            if t.guideline is None:
                flag = "(information)"
            else:
                flag = "ok" if t.ok else f"OUTSIDE {t.guideline[0]:.0f} .. {t.guideline[1]:.0f} deg"
            out.append(f"  transmission  {t.what:<36} {t.min_deg:6.1f} .. {t.max_deg:6.1f} deg  {flag}")
        tg = self.toggle

        def m(x: float) -> str:
            return "> one stroke" if not math.isfinite(x) else f"{1e3 * x:.0f} mm"

        out.append(
            f"  four-bar  toggle margin {tg.margin_deg:.1f} deg (at bucket stroke {tg.at_stroke:.3f} m); "
            f"past the stroke ends: {m(tg.retract_margin)} retracted, {m(tg.extend_margin)} extended"
        )
        out.append(
            f"  forces at relief (ISO 6015 style, max over the stroke): bucket digging "
            f"{self.bucket_digging_force / 1e3:,.1f} kN, arm crowd {self.arm_crowd_force / 1e3:,.1f} kN"
        )
        return out


def _holding(model: ExcavatorModel, payload: float, grid: int) -> list[HoldingCheck]:
    from scipy.optimize import minimize

    lo, hi = model.qa_lower[1:], model.qa_upper[1:]
    axes = [np.linspace(lo[i], hi[i], grid) for i in range(3)]
    S = np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1).T
    qa = np.column_stack([np.zeros(len(S)), S])
    zero = np.zeros_like(qa)
    tr = inverse_dynamics_trajectory(model, qa, zero, zero, payload=payload)
    relief = model.hydraulics.relief_pressure
    push = np.array([c.head_area for c in model.cylinders]) * relief
    pull = np.array([c.rod_area for c in model.cylinders]) * relief

    def ratios(F):
        return np.where(F >= 0, F / push, -F / pull)

    R = ratios(tr.tau_a[:, 1:])
    out = []
    for i, c in enumerate(model.cylinders):
        k = int(np.argmax(R[:, i]))
        s0 = S[k]

        def neg(s, i=i):
            r = inverse_dynamics(
                model, np.concatenate([[0.0], np.clip(s, lo, hi)]), np.zeros(4), np.zeros(4), payload=payload
            )
            return -float(ratios(r.tau_a[1:])[i])

        res = minimize(neg, s0, method="L-BFGS-B", bounds=list(zip(lo, hi)), options={"maxiter": 50})
        s = np.clip(res.x, lo, hi) if -res.fun > R[k, i] else s0
        r = inverse_dynamics(model, np.concatenate([[0.0], s]), np.zeros(4), np.zeros(4), payload=payload)
        F = float(r.tau_a[1 + i])
        tip = r.bucket_state[:2] if r.bucket_state is not None else np.full(2, np.nan)
        out.append(
            HoldingCheck(
                cylinder=c.name,
                direction="push" if F >= 0 else "pull",
                needed=abs(F),
                available=float(push[i] if F >= 0 else pull[i]),
                ratio=float(F / push[i] if F >= 0 else -F / pull[i]),
                strokes=[float(x) for x in s],
                tip=[float(x) for x in tip],
            )
        )
    return out


def _points(model: ExcavatorModel, q: np.ndarray) -> dict[str, np.ndarray]:
    """World (x, z) of the linkage pins at a tree configuration (Pinocchio forward kinematics)."""
    m, d = model.pin_model, model.pin_data
    pin.framesForwardKinematics(m, d, q)
    pts = {}
    for key, joint in (
        ("A", "boom_pivot"),
        ("D", "boom_cylinder_pivot"),
        ("B", "arm_pivot"),
        ("P", "arm_cylinder_pivot"),
        ("C", "bucket_pivot"),
        ("U", "bucket_cylinder_pivot"),
        ("F", "side_link_pivot"),
        ("J", "h_link_pivot"),
    ):
        name = model.joint_name(joint)  # an imported model keeps its own joint names ([roles] of machine.toml)
        if not m.existJointName(name):
            raise ModelError(f"{model.urdf_path}: no joint {name!r} (the role {joint} of machine.toml [roles])")
        pts[key] = d.oMi[m.getJointId(name)].translation[[0, 2]].copy()
    loops = {lp.name: lp for lp in model.loops}
    for key, loop in (("E", "boom_cylinder"), ("Q", "arm_cylinder"), ("G", "bucket_fourbar")):
        pts[key] = d.oMf[loops[loop].frame_b].translation[[0, 2]].copy()
    return pts


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


#: (name, what, cylinder index, pin where the angle is, member 1 (from, to), member 2 (from, to), guideline?)
_PAIRS = (
    ("boom", "boom cylinder / lever A-E", 0, ("D", "E"), ("A", "E"), True),
    ("arm", "arm cylinder / lever B-Q", 1, ("P", "Q"), ("B", "Q"), True),
    ("bucket_side", "bucket cylinder / side link F-J", 2, ("U", "J"), ("F", "J"), True),
    ("side_h", "side link / H-link (at J)", 2, ("F", "J"), ("G", "J"), True),
    ("h_bucket", "H-link / bucket lever C-G (at G)", 2, ("J", "G"), ("C", "G"), True),
    ("bucket_h", "bucket cylinder / H-link (at J)", 2, ("U", "J"), ("G", "J"), False),
)


def _sweeps(model: ExcavatorModel, n: int) -> tuple[list[AngleRange], tuple[float, float], dict]:
    """Transmission angles over each stroke; the four-bar's smallest dead-centre margin; Phi along the sweeps."""
    lo, hi = model.qa_lower, model.qa_upper
    values: dict[str, list[float]] = {p[0]: [] for p in _PAIRS}
    phis: dict[int, list[tuple[float, np.ndarray]]] = {1: [], 2: [], 3: []}
    margin = (math.inf, 0.0)
    for j in (1, 2, 3):
        for s in np.linspace(lo[j], hi[j], n):
            qa = model.qa_mid.copy()
            qa[j] = s
            q = close_loops(model, qa)
            phis[j].append((float(s), Phi(model, q)))
            p = _points(model, q)
            for name, _, cyl, (a0, a1), (b0, b1), _ in _PAIRS:
                if cyl == j - 1:
                    ang = _angle(p[a1] - p[a0], p[b1] - p[b0])
                    values[name].append(ang)
                    if name in ("side_h", "h_bucket") and min(ang, 180 - ang) < margin[0]:
                        margin = (min(ang, 180 - ang), float(s))
    out = [
        AngleRange(
            name, what, model.cylinders[cyl].name, min(values[name]), max(values[name]), GUIDELINE_DEG if g else None
        )
        for name, what, cyl, _, _, g in _PAIRS
    ]
    return out, margin, phis


def _fourbar_branch(model: ExcavatorModel, stroke: float) -> tuple[float, float]:
    """The assembly branch of the bucket four-bar at a bucket stroke (m): the signs (sJ, sG) of
    cross(F - U, J - U) and cross(C - J, G - J), from the model's closed tree (Pinocchio) at that stroke."""
    qa = model.qa_mid.copy()
    qa[3] = stroke
    p = _points(model, close_loops(model, qa))

    def cross(a, b):
        return float(a[0] * b[1] - a[1] * b[0])

    return math.copysign(1.0, cross(p["F"] - p["U"], p["J"] - p["U"])), math.copysign(
        1.0, cross(p["C"] - p["J"], p["G"] - p["J"])
    )


def _fourbar_state(model: ExcavatorModel, L, branch: tuple[float, float]):
    """Closed form of the bucket four-bar in the arm frame at bucket-cylinder lengths ``L`` (m), on ``branch``.

    Returns:
        (h2, side, J, G): the smaller of the two triangles' squared heights (negative: the linkage cannot
        close), the sign of the side link / H-link turn at J (it changes where they line up: toggle), and
        the pins J and G (n, 2) in the arm frame (m).
    """
    g = model.geometry
    sj, sg = branch
    fj, jg, cg = (float(np.hypot(*v)) for v in (g.J_side, g.G_h, g.G_b))
    L = np.atleast_1d(np.asarray(L, float))
    d = g.F - g.U
    dist = math.hypot(*d)
    a = (L**2 - fj**2 + dist**2) / (2 * dist)
    h2j = L**2 - a**2
    nrm = np.array([-d[1], d[0]]) / dist
    J = g.U + np.outer(a / dist, d) + sj * np.outer(np.sqrt(np.abs(h2j)), nrm)
    e = g.C - J
    dd = np.hypot(e[:, 0], e[:, 1])
    b = (jg**2 - cg**2 + dd**2) / (2 * dd)
    h2g = jg**2 - b**2
    nrm2 = np.stack([-e[:, 1], e[:, 0]], axis=1) / dd[:, None]
    G = J + (b / dd)[:, None] * e + sg * np.sqrt(np.abs(h2g))[:, None] * nrm2
    side = np.sign((J - g.F)[:, 0] * (G - J)[:, 1] - (J - g.F)[:, 1] * (G - J)[:, 0])
    return np.minimum(h2j, h2g), side, J, G


def _toggle_margins(model: ExcavatorModel, n: int = 4001) -> tuple[float, float]:
    """How far (m) the bucket cylinder could go past L_min and L_max before the four-bar toggles or cannot close.

    Each end follows the branch the model is assembled on at that stroke end (:func:`_fourbar_branch`),
    not whichever solution of the two triangles would close.
    """
    c = model.cylinders[2]

    def margin(L_end, L_far, branch):
        Ls = np.linspace(L_end, L_far, n)
        h2, side, _, _ = _fourbar_state(model, Ls, branch)
        bad = (h2 < 0) | (side != side[0])
        k = int(np.argmax(bad)) if np.any(bad) else -1
        return math.inf if k < 0 else abs(Ls[k] - L_end)

    stroke = c.stroke
    lo, hi = float(model.qa_lower[3]), float(model.qa_upper[3])
    return (
        margin(c.length_min, max(1e-3, c.length_min - stroke), _fourbar_branch(model, lo)),
        margin(c.length_max, c.length_max + stroke, _fourbar_branch(model, hi)),
    )


def design_checks(model: ExcavatorModel, *, grid: int = 9, sweep: int = 121) -> DesignChecks:
    """Compute the design checks of a model.

    Args:
        model: the excavator.
        grid: points per stroke of the holding grid (grid^3 samples).
        sweep: samples per stroke for the angle and force sweeps.

    Returns:
        The :class:`DesignChecks`; its ``warnings`` name every failed check.
    """
    payload = model.bucket.capacity * model.bucket.soil_density
    relief = model.hydraulics.relief_pressure
    holding = _holding(model, payload, grid)
    transmission, (margin_deg, at), phis = _sweeps(model, sweep)
    retract, extend = _toggle_margins(model)
    toggle = ToggleCheck(margin_deg, at - float(model.qa_lower[3]), retract, extend, model.cylinders[2].stroke)
    g = model.geometry
    CT = float(np.hypot(*g.T))
    ib, ia = model.joint_index("bucket_pivot"), model.joint_index("arm_pivot")
    bkt, arm = model.cylinders[2], model.cylinders[1]
    dig = max(bkt.head_area * relief / (abs(P[ib, 3]) * CT) for _, P in phis[3])
    crowd = max(arm.head_area * relief / (abs(P[ia, 2]) * (float(np.hypot(*g.C)) + CT)) for _, P in phis[2])
    warnings = []
    for h in holding:
        if not h.ok:
            warnings.append(
                f"the {h.cylinder} cylinder cannot hold a full bucket ({payload:,.0f} kg) at strokes "
                f"[{', '.join(f'{s:.3f}' for s in h.strokes)}] m (tip at {h.tip[0]:.2f}, {h.tip[1]:.2f} m): "
                f"{h.needed / 1e3:,.0f} kN {h.direction} needed, {h.available / 1e3:,.0f} kN at relief"
            )
    for t in transmission:
        if not t.ok:
            warnings.append(
                f"transmission angle {t.what} runs {t.min_deg:.1f} .. {t.max_deg:.1f} deg over the {t.cylinder} "
                f"stroke, outside the {t.guideline[0]:.0f} .. {t.guideline[1]:.0f} deg guideline"
            )
    if margin_deg < 10.0:
        warnings.append(
            f"the bucket four-bar comes within {margin_deg:.1f} deg of toggle (at stroke {toggle.at_stroke:.3f} m)"
        )
    return DesignChecks(payload, relief, holding, transmission, toggle, float(dig), float(crowd), warnings)
