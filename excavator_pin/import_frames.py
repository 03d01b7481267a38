"""The importer's conversion of a user's tree to our conventions: frames, coordinate maps, inertias.

From a :class:`~excavator_pin.import_mjcf.SourceTree` (the user's cut-open tree at an assembled pose) and
the role map, :func:`convert` computes our model (:data:`excavator_pin.model.TOPOLOGY`, our joint and
link names) in our conventions, checking each and refusing what cannot be converted:

* the root frame on the ground plane (``ground_z`` of the role map, in the user's world) on the swing
  axis, z up; the swing axis must be vertical and gravity along -z;
* x forward in the arm plane (toward the arm pivot) at the file's swing angle, which becomes swing 0;
  every planar hinge axis parallel to the boom pivot's (the plane normal), every slide in the plane;
* planar joints about -y (a user's joint about +y gets the coordinate's sign flipped), each link frame
  on its pin with x toward the next pin (boom -> arm pivot, arm -> bucket pivot, bucket -> tip, side link
  -> H-link pivot, H-link -> bucket pin, cylinder barrel -> rod pin), so the file's pose gives the angles;
* the cylinder rods' coordinates are strokes ``s = L - L_min`` (L pin to pin), the rod frame on the rod pin;
* pins are points on their axis lines: a pin's offset along the plane normal does not change the
  mechanism, so pins are moved into the plane through the swing axis (reported); the tip may not be off
  that plane;
* the passive joints' ranges (the assembly branch) are traced by continuation from the file's pose over
  each cylinder's stroke range, with a 0.02 rad margin.

Each coordinate maps as ``q_ours = scale * q_user + offset`` (scale +-1). Units: m, rad, kg, kg m^2.
The URDF and loop files of the converted tree are written, and the passive ranges traced on them, by
:mod:`excavator_pin.import_write` (``LINK_OF_ROLE`` re-exported here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .import_mjcf import ImporterError, SourceTree
from .import_write import LINK_OF_ROLE, trace_passive_ranges, write_loops, write_urdf
from .model import CYLINDER_NAMES, TOPOLOGY

__all__ = ["LINK_OF_ROLE", "LOOP_LINKS", "PASSIVE_MARGIN", "Converted", "convert"]

#: the four loop cuts by the links they join (the bucket cylinder may join the side link or the H-link at J)
LOOP_LINKS = {
    frozenset(("boom_cylinder_rod", "boom")): "boom_cylinder",
    frozenset(("arm_cylinder_rod", "arm")): "arm_cylinder",
    frozenset(("bucket_cylinder_rod", "side_link")): "bucket_cylinder",
    frozenset(("bucket_cylinder_rod", "h_link")): "bucket_cylinder",
    frozenset(("h_link", "bucket")): "bucket_fourbar",
}
#: added on each side of the traced range of a passive joint (rad)
PASSIVE_MARGIN = 0.02
_LENGTH_FLOOR = 1e-3  # m: two pins closer than this cannot define a frame


@dataclass
class Converted:
    """Our model of a user's tree.

    Attributes:
        urdf, loops: the texts of ``excavator.urdf`` and ``loops.toml``.
        maps: our joint -> (user joint, scale, offset) with ``q_ours = scale q_user + offset``.
        root: our root frame in the user's world; qa_file: (4,) our qa of the file's pose;
            q_file: our joint -> value at the file's pose.
        lengths: cylinder -> (L_min, L_max) pin to pin (m); total_mass: kg.
        tip_world: (3,) the tip in the user's world at the file's pose (m).
        notes, warnings: what was converted or left out.
    """

    urdf: str
    loops: str
    maps: dict[str, tuple[str, float, float]]
    root: pin.SE3
    qa_file: np.ndarray
    q_file: dict[str, float]
    lengths: dict[str, tuple[float, float]]
    total_mass: float
    tip_world: np.ndarray
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def _joint_axis(jm) -> tuple[str, np.ndarray] | None:
    name = jm.shortname()
    unit = {"X": np.array([1.0, 0, 0]), "Y": np.array([0, 1.0, 0]), "Z": np.array([0, 0, 1.0])}
    if name in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return "R", unit[name[-1]]
    if name in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        return "P", unit[name[-1]]
    if name == "JointModelRevoluteUnaligned":
        return "R", np.array(jm.extract().axis)
    if name == "JointModelPrismaticUnaligned":
        return "P", np.array(jm.extract().axis)
    return None


def _rot2(a: float, v) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _wrap(a: float) -> float:
    return a - 2 * math.pi * round(a / (2 * math.pi))


def convert(
    tree: SourceTree, roles, cylinders: dict[str, dict], limits: dict[str, tuple[float, float]] | None = None
) -> Converted:
    """Our model of ``tree`` (see the module docstring).

    Args:
        tree: the user's tree at an assembled pose.
        roles: the role map (:class:`excavator_pin.importers.Roles`).
        cylinders: cylinder name -> its [[cylinder]] table (``length_min`` / ``length_max`` used if given).
        limits: our joint -> (effort N or N m, velocity m/s or rad/s) for the URDF (default 1e7, 5).

    Raises:
        ImporterError: a convention that cannot be met, named with the user's joint or body.
    """
    pm, path, tol, rp = tree.model, tree.path, roles.tolerance, roles.path
    data = pm.createData()
    pin.framesForwardKinematics(pm, data, tree.q0)
    notes, warnings = [], []

    def W(j: int) -> pin.SE3:
        return tree.world * data.oMi[j]

    jid: dict[str, int] = {}
    axes: dict[str, np.ndarray] = {}
    for role, name in roles.joints.items():
        if not pm.existJointName(name):
            raise ImporterError(f"{path}: joint {name!r} ([joints] {role} of {rp}) is not a joint of the machine")
        j = pm.getJointId(name)
        kind = _joint_axis(pm.joints[j])
        want = "P" if role.endswith("_cylinder") else "R"
        if kind is None or kind[0] != want:
            what = "a prismatic (slide)" if want == "P" else "a revolute (hinge) with limits or none"
            raise ImporterError(f"{path}: joint {name!r} ({role}) is {pm.joints[j].shortname()}, expected {what}")
        jid[role] = j
        axes[role] = W(j).rotation @ kind[1]
    extra = [pm.names[j] for j in range(1, pm.njoints) if j not in jid.values()]
    if extra:
        raise ImporterError(f"{path}: joints {extra} have no role in {rp} [joints] (or list them in [import] lock)")
    for role, par in TOPOLOGY.items():
        got, want = pm.parents[jid[role]], 0 if par is None else jid[par]
        if got != want:
            g = "the fixed root" if got == 0 else repr(pm.names[got])
            w = "the fixed root" if want == 0 else f"{pm.names[want]!r} ({par})"
            raise ImporterError(f"{path}: joint {roles.joints[role]!r} ({role}) hangs from {g}, expected from {w}")
    link_of = {0: "undercarriage", **{j: LINK_OF_ROLE[r] for r, j in jid.items()}}

    # ---- vertical swing axis, one plane, gravity down ------------------------------------------------
    z = np.array([0.0, 0.0, 1.0])
    g = np.asarray(tree.gravity, float)
    if (np.linalg.norm(g) > 0 and np.linalg.norm(np.cross(g, z)) > tol * np.linalg.norm(g)) or g[2] > 0:
        raise ImporterError(f"{path}: gravity {g.tolist()} m/s2 is not along -z: the model takes z up")
    if abs(np.linalg.norm(g) - 9.81) > 1e-9:
        warnings.append(f"gravity of the file is {np.linalg.norm(g):.6g} m/s2; the model uses 9.81 m/s2")
    a_sw = axes["swing"]
    if np.linalg.norm(np.cross(a_sw, z)) > tol:
        raise ImporterError(
            f"{path}: the swing joint {roles.joints['swing']!r} turns about {np.round(a_sw, 6).tolist()} in the "
            "world: the swing axis must be vertical (z)"
        )
    n = axes["boom_pivot"] / np.linalg.norm(axes["boom_pivot"])
    if abs(n @ z) > tol:
        raise ImporterError(f"{path}: the boom pivot {roles.joints['boom_pivot']!r}: its axis is not horizontal")
    for role, a in axes.items():
        if role == "swing":
            continue
        bad = abs(a @ n) > tol if role.endswith("_cylinder") else np.linalg.norm(np.cross(a, n)) > tol
        if bad:
            what = "slides out of" if role.endswith("_cylinder") else "turns about an axis not normal to"
            raise ImporterError(
                f"{path}: joint {roles.joints[role]!r} ({role}) {what} the boom's plane: the front must be planar"
            )
    p_s = W(jid["swing"]).translation
    O = p_s + (roles.ground_z - p_s[2]) * z
    x0 = np.cross(n, z)
    x0 /= np.linalg.norm(x0)
    if x0 @ (W(jid["arm_pivot"]).translation - O) < 0:
        x0 = -x0
    y0 = np.cross(z, x0)
    root = pin.SE3(np.column_stack([x0, y0, z]), O)
    lateral: list[float] = []

    def p2(p: np.ndarray) -> np.ndarray:
        d = root.actInv(np.asarray(p, float))
        lateral.append(abs(d[1]))
        return np.array([d[0], d[2]])

    pts = {r: p2(W(jid[r]).translation) for r in jid if r != "swing" and not r.endswith("_cylinder")}

    # ---- loops and tip -------------------------------------------------------------------------------
    cut: dict[str, np.ndarray] = {}
    for s1, s2 in tree.loops:
        w1, w2 = (W(s.joint).act(s.placement.translation) for s in (s1, s2))
        if np.linalg.norm(w1 - w2) > tol:
            raise ImporterError(
                f"{path}: {s1.label} and {s2.label} are {np.linalg.norm(w1 - w2):.3g} m apart in the file's pose: "
                "the two points of a cut pin must coincide"
            )
        links = (link_of[s1.joint], link_of[s2.joint])
        name = LOOP_LINKS.get(frozenset(links))
        if name is None:
            raise ImporterError(
                f"{path}: {s1.label} joins the {links[0]} to the {links[1]} (by the roles of {rp}): not one of the "
                "four loop cuts (boom cylinder rod-boom, arm cylinder rod-arm, bucket cylinder rod-side link or "
                "H-link, H-link-bucket)"
            )
        if name in cut:
            raise ImporterError(f"{path}: {s1.label}: a second cut of the {name} loop (model twin cylinders as one)")
        cut[name] = p2(w1)
    missing = [k for k in ("boom_cylinder", "arm_cylinder", "bucket_cylinder", "bucket_fourbar") if k not in cut]
    if missing:
        raise ImporterError(f"{path}: no loop cut found for {missing} (the file's <connect> or {rp} [[loop]])")
    J = pts["h_link_pivot"]
    if np.linalg.norm(cut["bucket_cylinder"] - J) > tol:
        raise ImporterError(
            f"{path}: the bucket cylinder's rod pin is {np.linalg.norm(cut['bucket_cylinder'] - J):.3g} m from the "
            f"H-link pivot {roles.joints['h_link_pivot']!r}: the model needs them on one pin"
        )
    if link_of[tree.tip.joint] != "bucket":
        raise ImporterError(f"{path}: the tip {tree.tip.label!r} ({rp} [tip]) is not on the bucket")
    tip_world = W(tree.tip.joint).act(tree.tip.placement.translation)
    T = p2(tip_world)
    if lateral[-1] > tol:
        raise ImporterError(
            f"{path}: the tip {tree.tip.label!r} is {lateral[-1]:.4g} m off the plane through the swing axis "
            "and the arm: the model's tip is on the centre line"
        )
    if max(lateral) > tol:
        notes.append(f"pins moved along their axes into the plane of the swing axis (up to {max(lateral):.4g} m)")

    # ---- our frames ------------------------------------------------------------------------------------
    A, D, B, P = pts["boom_pivot"], pts["boom_cylinder_pivot"], pts["arm_pivot"], pts["arm_cylinder_pivot"]
    C, U, F = pts["bucket_pivot"], pts["bucket_cylinder_pivot"], pts["side_link_pivot"]
    E, Q, G = cut["boom_cylinder"], cut["arm_cylinder"], cut["bucket_fourbar"]
    spans = {
        "boom": (A, B),
        "arm": (B, C),
        "bucket": (C, T),
        "side_link": (F, J),
        "h_link": (J, G),
        "boom_cylinder_barrel": (D, E),
        "arm_cylinder_barrel": (P, Q),
        "bucket_cylinder_barrel": (U, J),
    }
    origin = {"undercarriage": np.zeros(2), "upper_structure": np.zeros(2)}
    phi = {"undercarriage": 0.0, "upper_structure": 0.0}
    for link, (a, b) in spans.items():
        if np.linalg.norm(b - a) < _LENGTH_FLOOR:
            raise ImporterError(f"{path}: the {link}'s two pins coincide: it cannot be converted")
        origin[link], phi[link] = a, math.atan2(b[1] - a[1], b[0] - a[0])
    for c, rodpin in zip(CYLINDER_NAMES, (E, Q, J)):
        origin[f"{c}_cylinder_rod"], phi[f"{c}_cylinder_rod"] = rodpin, phi[f"{c}_cylinder_barrel"]

    def frame(link: str) -> pin.SE3:
        o, a = origin[link], phi[link]
        return root * pin.SE3(pin.utils.rotate("y", -a), np.array([o[0], 0.0, o[1]]))

    parent = {r: link_of[pm.parents[jid[r]]] for r in jid}
    maps, q_file, lengths, jorigin = {}, {}, {}, {}
    for role in TOPOLOGY:
        user = roles.joints[role]
        u0 = float(tree.q0[pm.joints[jid[role]].idx_q])
        link, par = LINK_OF_ROLE[role], parent[role]
        if role == "swing":
            sign = 1.0 if axes[role] @ z > 0 else -1.0
            q_file[role], jorigin[role] = 0.0, np.zeros(2)
        elif role.endswith("_cylinder"):
            cname = role.split("_")[0]
            d = origin[link] - origin[par]
            L_file = float(np.hypot(*d))
            sign = 1.0 if axes[role] @ frame(par).rotation[:, 0] > 0 else -1.0
            lengths[cname] = _lengths(path, rp, user, tree.ranges.get(user), cylinders.get(cname, {}), L_file, u0, sign)
            q_file[role] = L_file - lengths[cname][0]
            jorigin[role] = np.array([lengths[cname][0], 0.0])
        else:
            sign = 1.0 if axes[role] @ frame(par).rotation[:, 1] < 0 else -1.0  # ours: about -y
            q_file[role] = _wrap(phi[link] - phi[par])
            jorigin[role] = _rot2(-phi[par], origin[link] - origin[par])
        maps[role] = (user, sign, q_file[role] - sign * u0)

    # ---- inertias in our frames ---------------------------------------------------------------------
    inertia = {"undercarriage": root.actInv(tree.world.act(pm.inertias[0]))}
    for role, j in jid.items():
        inertia[LINK_OF_ROLE[role]] = frame(LINK_OF_ROLE[role]).actInv(W(j).act(pm.inertias[j]))
    user_body = {"undercarriage": "the fixed root body", **{LINK_OF_ROLE[r]: repr(roles.joints[r]) for r in jid}}
    for link, I in inertia.items():
        ev = np.linalg.eigvalsh(I.inertia)
        if I.mass < 0 or (I.mass > 0 and (ev[0] <= 0 or ev[0] + ev[1] < ev[2] - 1e-9 * max(1.0, ev[2]))):
            raise ImporterError(
                f"{path}: the body moved by {user_body[link]}: mass {I.mass:g} kg, principal moments "
                f"{np.round(ev, 6).tolist()} kg m2: not a physical inertia"
            )
    tip_local = frame("bucket").actInv(tip_world)
    points = {
        "boom_cylinder": ((0, 0), _rot2(-phi["boom"], E - A)),
        "arm_cylinder": ((0, 0), _rot2(-phi["arm"], Q - B)),
        "bucket_cylinder": ((0, 0), jorigin["h_link_pivot"]),
        "bucket_fourbar": (_rot2(-phi["h_link"], G - J), _rot2(-phi["bucket"], G - C)),
    }
    qa_file = np.array([q_file[r] for r in ("swing", "boom_cylinder", "arm_cylinder", "bucket_cylinder")])
    ranges = {r: _mapped(tree.ranges.get(roles.joints[r]), maps[r]) for r in TOPOLOGY}
    swing = ranges["swing"] if ranges["swing"] is not None else (-math.pi, math.pi)
    if swing[1] - swing[0] >= 2 * math.pi - 1e-9:
        swing = (-math.pi, math.pi)
    ranges["swing"] = swing
    for c in CYLINDER_NAMES:
        ranges[f"{c}_cylinder"] = (0.0, lengths[c][1] - lengths[c][0])
    lim = limits or {}
    text = write_urdf(roles.name, parent, jorigin, inertia, tip_local, ranges, q_file, lim, provisional=True)
    traced = trace_passive_ranges(text, points, q_file, ranges, path)
    for role, (lo, hi) in traced.items():
        given = ranges[role]
        if given is not None and (lo < given[0] - 1e-9 or hi > given[1] + 1e-9):
            warnings.append(
                f"joint {roles.joints[role]!r} ({role}): its range in the file stops the linkage before the "
                f"cylinders' stroke limits (the model uses the traced range)"
            )
        ranges[role] = (lo - PASSIVE_MARGIN, hi + PASSIVE_MARGIN)
    urdf = write_urdf(roles.name, parent, jorigin, inertia, tip_local, ranges, q_file, lim, provisional=False)
    return Converted(
        urdf=urdf,
        loops=write_loops(points),
        maps=maps,
        root=root,
        qa_file=qa_file,
        q_file=q_file,
        lengths=lengths,
        total_mass=float(sum(I.mass for I in inertia.values())),
        tip_world=tip_world,
        notes=notes,
        warnings=warnings,
    )


def _lengths(path, rp, user, rng, table, L_file, u0, sign) -> tuple[float, float]:
    """(L_min, L_max) from the file's slide range, or the role map's length_min / length_max (checked equal)."""
    given = (table.get("length_min"), table.get("length_max"))
    from_file = None
    if rng is not None:
        ends = sorted(L_file + sign * (np.array(rng) - u0))
        from_file = (float(ends[0]), float(ends[1]))
    if from_file is None and None in given:
        raise ImporterError(f"{path}: slide {user!r} has no range: give [[cylinder]] length_min and length_max in {rp}")
    if from_file is not None and any(g is not None and abs(g - f) > 1e-6 for g, f in zip(given, from_file)):
        raise ImporterError(
            f"{rp}: [[cylinder]] {table.get('name')!r} length_min, length_max {list(given)} m disagree with the "
            f"range of slide {user!r} in {path} (pin to pin {np.round(from_file, 6).tolist()} m)"
        )
    L = from_file if from_file is not None else (float(given[0]), float(given[1]))
    if not L[0] < L[1]:
        raise ImporterError(f"{path}: slide {user!r}: empty stroke range (pin to pin {list(L)} m)")
    return L


def _mapped(rng, m) -> tuple[float, float] | None:
    if rng is None:
        return None
    a, b = (m[1] * x + m[2] for x in rng)
    return (min(a, b), max(a, b))
