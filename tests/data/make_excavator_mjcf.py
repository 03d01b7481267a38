"""Write ``excavator_mjcf.xml`` and ``excavator_mjcf_roles.toml``: the shipped 30 t model as a user's MJCF.

The test file of the importer (``tests/test_importers.py``), written by us from our own model's
numbers (``models/excavator_30t``), not copied from anywhere. It is the 30 t machine assembled at
mid-strokes, written the way a MuJoCo user might write it, so that every conversion the importer
makes is exercised:

* other names (``slew``, ``boom_hinge``, ``stick``, ``rocker``, ``dogbone``, ...);
* body frames placed and turned differently from ours (origins near the centres of mass, turned
  about the hinge axis, some flipped upside down so that their hinge axes point the other way),
  inertias as ``fullinertia`` in those frames, orientations as ``quat``, ``euler`` and ``axisangle``;
* the machine standing at (5, -3) in the world turned 30 deg, its root body above the ground;
* a welded (jointless) tooth bar on the bucket carrying the tip site and part of the bucket's mass;
* joint defaults (classes, ``childclass``), hinge ranges in degrees, slide ranges in m, a hinge
  ``ref`` and slide coordinates of three kinds (pin-to-pin length, stroke, displacement, reversed);
* the four loop cuts as ``<connect>`` equalities: body/anchor form in either order, the bucket
  cylinder joined to the H-link (not the side link) at their common pin, one by two sites;
* a dump truck as the first top-level body and a height-field terrain (Pinocchio's MJCF parser
  reads only the first top-level body and refuses height fields).

Run ``python tests/data/make_excavator_mjcf.py`` to regenerate; ``test_importers.py`` checks that the
committed files are what this script writes.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

import excavator_pin as ep  # noqa: E402
from excavator_pin.model import _read_toml  # noqa: E402

#: where the machine stands in the MuJoCo world: (x, y) of the swing axis (m), heading (deg)
STAND = (5.0, -3.0, 30.0)
#: the assembled configuration written: swing (rad), boom, arm, bucket strokes (m)
QA_FILE = (0.0, 0.70, 0.85, 0.60)

# our link -> (user body name, parent body, joint name or None, frame offset in our link frame:
#              (turn about y in deg, flip upside down, translation), hinge axis reversed)
BODIES = {
    "undercarriage": ("carrier", None, None, (0.0, False, (0.0, 0.0, 0.565)), False),
    "upper_structure": ("house", "carrier", "slew", (0.0, False, (0.0, 0.0, 1.2)), False),
    "boom": ("boom", "house", "boom_hinge", (20.0, False, (3.0, 0.0, 0.4)), True),
    "arm": ("stick", "boom", "stick_hinge", (-10.0, True, (1.0, 0.0, 0.1)), False),
    "bucket": ("bucket", "stick", "bucket_hinge", (90.0, False, (0.5, 0.0, 0.2)), False),
    "boom_cylinder_barrel": ("boom_ram", "house", "boom_ram_hinge", (0.0, False, (0.3, 0.0, 0.0)), True),
    "boom_cylinder_rod": ("boom_ram_rod", "boom_ram", "boom_ram_slide", (0.0, False, (-0.9, 0.0, 0.0)), False),
    "arm_cylinder_barrel": ("stick_ram", "boom", "stick_ram_hinge", (0.0, True, (0.5, 0.0, 0.0)), True),
    "arm_cylinder_rod": ("stick_ram_rod", "stick_ram", "stick_ram_slide", (0.0, True, (-1.0, 0.0, 0.0)), False),
    "bucket_cylinder_barrel": ("bucket_ram", "stick", "bucket_ram_hinge", (15.0, False, (0.4, 0.0, 0.0)), False),
    "bucket_cylinder_rod": ("bucket_ram_rod", "bucket_ram", "bucket_ram_slide", (0.0, False, (0.0, 0.0, 0.0)), True),
    "side_link": ("rocker", "stick", "rocker_hinge", (180.0, False, (0.35, 0.0, 0.0)), False),
    "h_link": ("dogbone", "rocker", "dogbone_hinge", (45.0, True, (0.31, 0.0, 0.0)), False),
}
ROLE = {
    "slew": "swing",
    "boom_hinge": "boom_pivot",
    "stick_hinge": "arm_pivot",
    "bucket_hinge": "bucket_pivot",
    "boom_ram_hinge": "boom_cylinder_pivot",
    "boom_ram_slide": "boom_cylinder",
    "stick_ram_hinge": "arm_cylinder_pivot",
    "stick_ram_slide": "arm_cylinder",
    "bucket_ram_hinge": "bucket_cylinder_pivot",
    "bucket_ram_slide": "bucket_cylinder",
    "rocker_hinge": "side_link_pivot",
    "dogbone_hinge": "h_link_pivot",
}
#: mass moved from the bucket to its welded tooth bar (kg), at the tip, with its own small inertia
TEETH_MASS = 60.0


def num(x: float) -> str:
    """A float to 12 decimals (round-off below 1e-12 dropped), -0 as 0."""
    x = round(float(x), 12)
    return "0" if x == 0 else repr(x)


def vec(v) -> str:
    return " ".join(num(c) for c in v)


def offset(turn_deg: float, flip: bool, t) -> pin.SE3:
    """The user's frame in our link frame: turned about y, optionally upside down (pi about x)."""
    a = math.radians(turn_deg)
    R = pin.utils.rotate("y", a)
    if flip:
        R = R @ pin.utils.rotate("x", math.pi)
    return pin.SE3(R, np.array(t, float))


def quat(R: np.ndarray) -> str:
    """MuJoCo quaternion (w x y z) of a rotation."""
    q = pin.Quaternion(R).coeffs()  # x y z w
    return vec((q[3], q[0], q[1], q[2]))


def full_inertia(I: pin.Inertia) -> str:
    J = I.inertia
    return vec((J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]))


def build() -> tuple[str, str]:
    model = ep.load_model()
    pm, data = model.pin_model, model.pin_model.createData()
    q = ep.close_loops(model, np.array(QA_FILE))
    pin.forwardKinematics(pm, data, q)
    pin.updateFramePlacements(pm, data)
    x0, y0, yaw = STAND
    world = pin.SE3(pin.utils.rotate("z", math.radians(yaw)), np.array([x0, y0, 0.0]))
    ours = {"undercarriage": world}  # our link frames in the MuJoCo world
    inertia = {"undercarriage": pm.inertias[0]}
    for link in BODIES:
        if link != "undercarriage":
            fid = pm.getFrameId(link, pin.FrameType.BODY)
            jid = pm.frames[fid].parentJoint
            ours[link] = world * data.oMi[jid]
            inertia[link] = pm.inertias[jid]
    user = {link: ours[link] * offset(*spec[3]) for link, spec in BODIES.items()}  # user frames in the world
    loops = {lp.name: lp for lp in model.loops}

    def world_point(link: str, p) -> np.ndarray:
        return ours[link].act(np.asarray(p, float))

    def local(link: str, p_world) -> np.ndarray:
        return user[link].actInv(np.asarray(p_world, float))

    # the tooth bar: TEETH_MASS at the tip, a 1.3 m bar across the bucket; the bucket keeps the rest
    tip_local = pm.frames[model.tip_frame].placement.translation
    Ib = inertia["bucket"]
    teeth = pin.Inertia(TEETH_MASS, tip_local, np.diag([TEETH_MASS * 1.3**2 / 12, 0.5, TEETH_MASS * 1.3**2 / 12]))
    m_rest = Ib.mass - teeth.mass
    c_rest = (Ib.mass * Ib.lever - teeth.mass * teeth.lever) / m_rest

    def about_com(I: pin.Inertia) -> np.ndarray:  # rotational inertia about the point c_rest
        d = I.lever - c_rest
        return I.inertia + I.mass * (d @ d * np.eye(3) - np.outer(d, d))

    rest = pin.Inertia(m_rest, c_rest, about_com(Ib) - about_com(teeth))
    assert np.linalg.eigvalsh(rest.inertia)[0] > 0
    inertia["bucket"] = rest

    cyl_L = {}
    for c in model.cylinders:
        s = QA_FILE[1 + ["boom", "arm", "bucket"].index(c.name)]
        cyl_L[c.name] = (c.length_min, c.length_max, c.length_min + s, s)

    def joint_xml(link: str, indent: str) -> str:
        name = BODIES[link][2]
        role = ROLE[name]
        reverse = BODIES[link][4]
        R = user[link].rotation
        if role == "swing":
            return f'{indent}<joint name="{name}" type="hinge" pos="0 0 0" axis="0 0 1" range="-170 170"/>\n'
        jid = pm.getJointId(role)
        anchor = local(link, (world * data.oMi[jid]).translation)
        if role.endswith("_cylinder"):
            axis = R.T @ ours[link].rotation @ np.array([1.0, 0, 0])
            axis = -axis if reverse else axis
            cname = role.split("_")[0]
            L0, L1, Lf, sf = cyl_L[cname]
            if cname == "boom":  # qpos = pin-to-pin length
                ref, rng = Lf, (L0, L1)
            elif cname == "arm":  # qpos = stroke
                ref, rng = sf, (0.0, L1 - L0)
            else:  # qpos = displacement from the file's pose, axis reversed
                ref, rng = 0.0, (-(L1 - L0 - sf), sf)
            attrs = f'class="ram" pos="{vec(anchor)}" axis="{vec(axis)}" range="{vec(rng)}"'
            attrs += f' ref="{num(ref)}"' if ref else ""
            return f'{indent}<joint name="{name}" {attrs}/>\n'
        axis = R.T @ ours[link].rotation @ np.array([0.0, -1.0, 0])
        axis = -axis if reverse else axis
        attrs = f'name="{name}" pos="{vec(anchor)}"'
        if not (uses_class(link) and np.allclose(axis, [0, 1, 0], atol=1e-15)):  # else the class default
            attrs += f' axis="{vec(axis)}"'
        if role in ("boom_pivot", "arm_pivot", "bucket_pivot"):
            i = pm.joints[jid].idx_q
            lo, hi = model.q_lower[i], model.q_upper[i]
            sign = -1.0 if reverse else 1.0
            ref = 30.0 if role == "boom_pivot" else 0.0  # deg: qpos = 30 deg in the file's pose
            lim = sorted(sign * (np.array([lo, hi]) - q[i]))
            attrs += f' range="{vec(np.degrees(lim) + ref)}"'
            attrs += f' ref="{num(ref)}"' if ref else ""
        return f"{indent}<joint {attrs}/>\n"

    def uses_class(link: str) -> bool:  # childclass "pin", set on these bodies and inherited
        return link.endswith("barrel") or link in ("side_link", "h_link")

    def orient(link: str, rel: pin.SE3) -> str:
        if link == "boom":  # euler (deg, xyz): a pure turn about y
            ang = math.degrees(math.atan2(rel.rotation[0, 2], rel.rotation[0, 0]))
            assert np.allclose(rel.rotation, pin.utils.rotate("y", math.radians(ang)), atol=1e-12)
            return f'euler="0 {num(ang)} 0"'
        if link == "bucket":
            aa = pin.AngleAxis(rel.rotation)
            return f'axisangle="{vec(aa.axis)} {num(math.degrees(aa.angle))}"'
        return f'quat="{quat(rel.rotation)}"'

    def body_xml(link: str, depth: int) -> str:
        name, parent_body, joint, _, _ = BODIES[link]
        ind = "  " * depth
        parent_link = next((k for k, v in BODIES.items() if v[0] == parent_body), None)
        rel = user[link] if parent_link is None else user[parent_link].actInv(user[link])
        cls = ' childclass="pin"' if link.endswith("barrel") or link == "side_link" else ""
        out = f'{ind}<body name="{name}" pos="{vec(rel.translation)}" {orient(link, rel)}{cls}>\n'
        if joint:
            out += joint_xml(link, ind + "  ")
        I = offset(*BODIES[link][3]).actInv(inertia[link])
        out += f'{ind}  <inertial pos="{vec(I.lever)}" mass="{num(I.mass)}" fullinertia="{full_inertia(I)}"/>\n'
        out += geoms(link, ind + "  ")
        for lname, lp in loops.items():
            if lname == "bucket_fourbar" and link in ("h_link", "bucket"):
                side = "a" if link == "h_link" else "b"
                p = local(link, world_point(link, getattr(lp, f"point_{side}")))
                sname = "dogbone_end" if side == "a" else "bucket_ear"
                out += f'{ind}  <site name="{sname}" pos="{vec(p)}" size="0.03"/>\n'
        if link == "bucket":
            T = offset(*BODIES["bucket"][3])
            It = T.actInv(teeth)
            tip = T.actInv(tip_local)
            out += f'{ind}  <body name="tooth_bar" pos="{vec(tip)}">\n'
            out += f'{ind}    <inertial pos="0 0 0" mass="{num(It.mass)}" fullinertia="{full_inertia(It)}"/>\n'
            out += f'{ind}    <site name="teeth" pos="0 0 0" size="0.04"/>\n'
            out += f'{ind}    <geom type="box" size="0.05 0.65 0.05" rgba="0.7 0.7 0.72 1"/>\n'
            out += f"{ind}  </body>\n"
        for child, spec in BODIES.items():
            if spec[1] == name:
                out += body_xml(child, depth + 1)
        return out + f"{ind}</body>\n"

    def geoms(link: str, ind: str) -> str:
        """Visual capsules between the body's pins (MuJoCo's fromto), massless."""
        pts = {
            "boom": ("boom_pivot", "arm_pivot"),
            "arm": ("arm_pivot", "bucket_pivot"),
            "side_link": ("side_link_pivot", "h_link_pivot"),
            "boom_cylinder_barrel": ("boom_cylinder_pivot", "boom_cylinder"),
            "arm_cylinder_barrel": ("arm_cylinder_pivot", "arm_cylinder"),
            "bucket_cylinder_barrel": ("bucket_cylinder_pivot", "bucket_cylinder"),
        }
        if link not in pts:
            return ""
        a, b = (local(link, (world * data.oMi[pm.getJointId(j)]).translation) for j in pts[link])
        if link.endswith("barrel"):  # the barrel from its pin to the rod's end at zero stroke
            b = a + (b - a) * 0.9
        return f'{ind}<geom type="capsule" fromto="{vec(a)} {vec(b)}" size="0.08" rgba="0.95 0.72 0.1 1"/>\n'

    # equalities: body/anchor (anchor in body1's frame), either order; one by sites
    def anchor(link: str, lname: str, side: str) -> np.ndarray:
        return local(link, world_point(getattr(loops[lname], f"link_{side}"), getattr(loops[lname], f"point_{side}")))

    eq = (
        f'    <connect name="boom_ram_pin" body1="boom_ram_rod" body2="boom" '
        f'anchor="{vec(anchor("boom_cylinder_rod", "boom_cylinder", "a"))}"/>\n'
        f'    <connect name="stick_ram_pin" body1="stick" body2="stick_ram_rod" '
        f'anchor="{vec(anchor("arm", "arm_cylinder", "b"))}"/>\n'
        f'    <connect name="bucket_ram_pin" body1="bucket_ram_rod" body2="dogbone" '
        f'anchor="{vec(anchor("bucket_cylinder_rod", "bucket_cylinder", "a"))}"/>\n'
        '    <connect name="dogbone_pin" site1="dogbone_end" site2="bucket_ear"/>\n'
    )
    xml = (
        "<!-- GENERATED by tests/data/make_excavator_mjcf.py from models/excavator_30t: do not edit by hand.\n"
        "     The shipped 30 t excavator written as a user's MJCF, the test file of the importer. -->\n"
        '<mujoco model="excavator_30t_mjcf">\n'
        '  <compiler angle="degree" autolimits="true"/>\n'
        '  <option timestep="0.001"><flag contact="disable"/></option>\n'
        "  <default>\n"
        '    <geom contype="0" conaffinity="0" mass="0"/>\n'
        '    <default class="pin"><joint type="hinge" axis="0 1 0"/></default>\n'
        '    <default class="ram"><joint type="slide"/></default>\n'
        "  </default>\n"
        "  <asset>\n"
        '    <hfield name="terrain" nrow="3" ncol="3" size="4 4 0.5 0.1" elevation="0 0 0 0 1 0 0 0 0"/>\n'
        "  </asset>\n"
        "  <worldbody>\n"
        '    <geom name="ground" type="plane" size="40 40 0.1"/>\n'
        '    <geom name="spoil" type="hfield" hfield="terrain" pos="14 -3 0"/>\n'
        '    <body name="dump_truck" pos="6 6 1.2">\n'
        '      <geom type="box" size="4 1.25 1.2" mass="12000"/>\n'
        "    </body>\n" + body_xml("undercarriage", 2) + "  </worldbody>\n"
        "  <equality>\n" + eq + "  </equality>\n"
        "  <actuator>\n"
        '    <motor name="swing_motor" joint="slew"/>\n'
        '    <motor name="boom_ram" joint="boom_ram_slide"/>\n'
        '    <motor name="stick_ram" joint="stick_ram_slide"/>\n'
        '    <motor name="bucket_ram" joint="bucket_ram_slide"/>\n'
        "  </actuator>\n"
        "</mujoco>\n"
    )
    return xml, roles_text(model)


def roles_text(model: ep.ExcavatorModel) -> str:
    """The role map and the machine data of the shipped machine.toml (what the MJCF does not carry)."""
    m = _read_toml(model.folder / "machine.toml")
    lines = [
        "# GENERATED by tests/data/make_excavator_mjcf.py: do not edit by hand.",
        "# Role map of excavator_mjcf.xml and the machine data an MJCF does not carry (docs/import-format.md).",
        "",
        "[import]",
        'name = "excavator_30t_mjcf"',
        'description = "the shipped 30 t excavator, imported from its MJCF"',
        "ground_z = 0.0",
        "",
        "[joints]",
    ]
    lines += [f'{role} = "{name}"' for name, role in ROLE.items()]
    lines += ["", "[tip]", 'site = "teeth"', ""]
    lines += ["[hydraulics]"] + [f"{k} = {v!r}" for k, v in m["hydraulics"].items()]
    sw = {k: v for k, v in m["swing"].items() if k != "joint"}
    lines += ["", "[swing]"] + [f"{k} = {v!r}" for k, v in sw.items()]
    for c in m["cylinder"]:
        lines += ["", "[[cylinder]]"] + [
            f"{k} = {v!r}".replace("'", '"') for k, v in c.items() if k in ("name", "count", "bore", "rod", "max_flow")
        ]
    b = m["bucket"]
    lines += ["", "[bucket]"]
    for k, v in b.items():
        lines.append(f"{k} = {v!r}")
    if "circuit" in m:  # the circuit's calibration (docs/circuit.md), as machine.toml has it
        lines += ["", "[circuit]"] + [f"{k} = {_inline(v)}" for k, v in m["circuit"].items()]
    return "\n".join(lines) + "\n"


def _inline(v) -> str:
    """A TOML value: numbers, strings, lists and inline tables."""
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_inline(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(_inline(x) for x in v) + "]"
    return repr(v).replace("'", '"')


def main() -> None:
    xml, roles = build()
    (HERE / "excavator_mjcf.xml").write_text(xml)
    (HERE / "excavator_mjcf_roles.toml").write_text(roles)


if __name__ == "__main__":
    main()
