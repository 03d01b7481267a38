"""The texts build-model writes besides the model files: a draft ``cycle.toml`` and the folder's ``README.md``.

The draft cycle is the shipped 30 t machine's truck-loading cycle scaled to the
new machine: horizontal distances and digging depths by ``kx = reach / 10.46 m``,
heights above the ground (lift and dump poses) by ``kz = dump height / 6.98 m``;
bucket angles, swing angles and durations kept; poses the new machine cannot
reach are moved to the nearest reachable ones and the truck is put under the
dump pose. SI units (m, rad, s).
"""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["cycle_text", "draft_cycle", "draft_script", "nearest_pose", "readme_text"]


#: the 30 t machine's cycle poses: (x, z, bucket angle, swing); z of the "ground" poses scales with kx
_POSES = {
    "dig_start": (7.6, 0.3, -1.75, 0.0, "x"),
    "dig_end": (4.9, 1.1, 2.95, 0.0, "x"),
    "via1": (7.2, -0.6, -1.95, 0.0, "x"),
    "via2": (5.4, -0.6, -2.6, 0.0, "x"),
    "lift_end": (5.8, 3.8, -2.7, 1.5708, "z"),
    "dump_end": (5.8, 3.8, -1.3, 1.5708, "z"),
}
#: strokes are kept this fraction of the stroke away from their ends in a repaired pose
_MARGIN = 0.002


def _pose_qa(model, target: np.ndarray, kx: float) -> tuple[np.ndarray, bool]:
    """qa reaching ``target`` (x, z, angle, swing) with every stroke inside its margin, or the nearest such pose.

    Returns (qa, moved): moved is True when the target itself was out of reach.
    """
    from scipy.optimize import minimize

    from .errors import PoseError
    from .kinematics import bucket_pose, inverse_bucket_pose

    lo, hi = model.qa_lower[1:], model.qa_upper[1:]
    m = _MARGIN * (hi - lo)
    try:
        qa = inverse_bucket_pose(model, target)
        if np.all(qa[1:] >= lo + m) and np.all(qa[1:] <= hi - m):
            return qa, False
    except PoseError:
        pass

    def cost(s):
        p = bucket_pose(model, np.concatenate([[target[3]], s])).as_array()
        dang = (p[2] - target[2] + np.pi) % (2 * np.pi) - np.pi
        return ((p[0] - target[0]) / kx) ** 2 + ((p[1] - target[1]) / kx) ** 2 + (0.5 * dang) ** 2

    axes = [np.linspace(lo[i] + m[i], hi[i] - m[i], 5) for i in range(3)]
    grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1).T
    s0 = grid[int(np.argmin([cost(s) for s in grid]))]
    res = minimize(cost, s0, method="L-BFGS-B", bounds=list(zip(lo + m, hi - m)))
    return np.concatenate([[target[3]], np.clip(res.x, lo + m, hi - m)]), True


def nearest_pose(model, target, scale: float = 1.0) -> np.ndarray:
    """qa (swing rad, strokes m) reaching the bucket pose ``target`` = (x m, z m, angle rad, swing rad).

    When the target is out of reach (or within 0.2 % of a stroke end), the nearest reachable pose: distances
    weighted by 1 / ``scale`` (the machine's size relative to the 30 t machine), angle differences by 0.5.
    """
    return _pose_qa(model, np.asarray(target, dtype=float), scale)[0]


#: the shipped 30 t machine's cylinder fill times (s): head area x stroke / max flow of each cylinder
#: (the durations of its cycle are written for them; drafts and the simulated operator scale by them)
REFERENCE_FILL_S = {
    "boom": 0.030787608 * 1.453 / 8e-3,
    "arm": 0.017671459 * 1.746 / 8e-3,
    "bucket": 0.014313882 * 1.251 / 4e-3,
}


def draft_cycle(
    model, kx: float, kz: float, name: str, source: str, *, dump_shift: float = 0.0, origin: str = ""
) -> tuple[str, list[str]]:
    """A draft motion script for ``model``: the 30 t cycle scaled by kx (distances, depths) and kz (heights).

    ``dump_shift`` (m) moves the lift and dump poses that much farther from the swing axis (to keep the
    truck clear of the machine); ``origin`` replaces the header's "by excavator-pin build-model from
    <source>" line.

    A scaled pose out of reach (or within 0.2 % of a stroke end) is replaced by the nearest reachable
    one; the truck stands under the dump pose's load, its box top below the bucket at lift and dump
    (0.15 m kz under the outline's lowest point, at most 2.9 m kz).

    Returns:
        (text, notes): the script and what was moved.
    """
    import pinocchio as pin

    from .closure import close_loops
    from .kinematics import bucket_pose

    notes = []
    poses = {}
    for key, (x, z, a, sw, zs) in _POSES.items():
        shift = dump_shift if key in ("lift_end", "dump_end") else 0.0
        target = np.array([x * kx + shift, z * (kx if zs == "x" else kz), a, sw])
        qa, moved = _pose_qa(model, target, kx)
        data = model.pin_model.createData()
        pin.framesForwardKinematics(model.pin_model, data, close_loops(model, qa))
        M = data.oMf[model.bucket_frame]
        bp = bucket_pose(model, qa)
        pose = (bp.x, bp.z, bp.angle, sw)
        outline = np.array([M.act(np.array([p[0], 0.0, p[1]])) for p in model.bucket.outline])
        load = M.act(np.asarray(model.bucket.soil_centroid, float))
        poses[key] = {"pose": pose, "low": float(outline[:, 2].min()), "load_r": float(np.hypot(load[0], load[1]))}
        if moved:
            notes.append(
                f"{key}: the scaled pose ({target[0]:.3f}, {target[1]:.3f}) m, {target[2]:.3f} rad is out of reach; "
                f"used ({pose[0]:.3f}, {pose[1]:.3f}) m, {pose[2]:.3f} rad"
            )
    box_top = min(2.9 * kz, min(poses[k]["low"] for k in ("lift_end", "dump_end")) - 0.15 * kz)
    # durations: the 30 t machine's, longer where a cylinder needs longer to fill at its flow, or the swing is slower
    kt = max(
        1.0,
        1.0482 / model.swing.max_speed,
        *(c.head_area * c.stroke / c.max_flow / REFERENCE_FILL_S[c.name] for c in model.cylinders),
    )
    truck = {
        "distance": poses["dump_end"]["load_r"],
        "box_height": box_top,
        "box_length": 5.5 * kx,
        "box_width": 2.5 * kx,
    }
    text = cycle_text(name, kx, kz, kt, source, {k: v["pose"] for k, v in poses.items()}, truck, origin=origin)
    return text, notes


def cycle_text(
    name: str, kx: float, kz: float, kt: float, source: str, poses: dict, truck: dict, *, origin: str = ""
) -> str:
    """The motion script text for given poses (key -> (x, z, angle, swing)), truck box (m), time scale kt.

    ``origin`` (optional) replaces "by excavator-pin build-model from <source>" in the header.
    """
    origin = origin or f"by excavator-pin build-model from {source}"

    def tf(t: float) -> str:
        return f"{t * kt:.1f}"

    def p(key: str) -> str:
        x, z, a, sw = poses[key]
        return f"{{ x = {x:.3f}, z = {z:.3f}, angle = {a:.3f}, swing = {sw:g} }}"

    return f"""# Draft truck-loading cycle for {name} (motion script, format 1).
# GENERATED {origin}: the 30 t machine's cycle with
# distances and depths x {kx:.4f} (reach ratio), heights x {kz:.4f} (dump-height ratio), durations
# x {kt:.3f} (the slowest cylinder fill or swing relative to the 30 t machine, at least 1),
# poses out of reach moved to the nearest reachable ones, the truck under the dump pose.
# Check the poses and the truck for your site before use.
# SI units: m, rad, s, m3. Poses are bucket poses in the arm plane: tip x (forward
# of the swing axis), tip z (above the track bottom), bucket angle (C->tip from
# the horizontal) and swing angle; `qa = [swing, boom, arm, bucket strokes]` may
# be given instead of x/z/angle/swing.
# Dig in front, swing about 90 deg to a truck on the left, dump, return.

[terrain]
points = [[-30.0, 0.0], [30.0, 0.0]]   # flat ground at the track bottom

[soil]
preset = "loam"                         # or: file = "soil.json" (relative to this file)

[truck]                                 # the bucket passes above the box (every phase)
swing = 1.5708                          # rad
distance = {truck["distance"]:.3f}                       # m, swing axis to box centre (under the dump pose's load)
box_height = {truck["box_height"]:.3f}                     # m, top of the side boards
box_length = {truck["box_length"]:.3f}
box_width = {truck["box_width"]:.3f}
# clearance = 0.1                       # m, bucket outline above the box while over it
# band = 1.0                            # m, smooth safety band around the box footprint

[options]
control_points = 10                     # per actuator; 6 are fixed by the boundary conditions
samples = 31

[constraints]                           # overrides; default = the machine's figures
# min_volume = capacity                 # m3, default: the bucket's heaped capacity
clearance = {0.05 * kx:.3f}                        # m, bucket outline above ground (lift, dump, return)

[dig]
start = {p("dig_start")}
end = {p("dig_end")}
# initial guess only: the optimiser starts from a path through these poses
via = [{p("via1")}, {p("via2")}]
tf = {tf(4.0)}                                # s, for min-torque mode (and the min-time search start)

[lift]
end = {p("lift_end")}
tf = {tf(5.5)}

[dump]
end = {p("dump_end")}
tf = {tf(3.6)}

[return]
end = {p("dig_start")}
tf = {tf(4.5)}
"""


#: the truck's near side is kept this far (m, times kx) outside the upper structure's tail swing circle
_TAIL_GAP = 0.3


def draft_script(model) -> str:
    """A sensible truck-loading motion script (TOML text, format 1) for any loaded model.

    The shipped 30 t machine's cycle (dig in front, swing 90 deg to a truck on the left, dump, return) scaled
    to this machine's workspace (:func:`excavator_pin.kinematics.workspace`): distances and depths by
    ``kx = reach / 10.46 m``, heights by ``kz = dump height / 6.98 m``, durations by the slowest cylinder fill
    or swing (see :func:`draft_cycle`). The truck stands under the dump pose's load with its box top below the
    bucket; when its near side would fall inside the upper structure's tail swing circle (or overlap the
    tracks; :func:`excavator_pin.truck.machine_footprint`), the lift and dump poses move outward until it is
    clear by 0.3 m x kx. The result is checked with :func:`excavator_pin.script.load_script` (reach, stroke
    margins, truck placement, load over the box).

    Args:
        model: a loaded :class:`~excavator_pin.model.ExcavatorModel`.

    Returns:
        The script's text; write it to a file and pass it as ``--script`` / to ``load_script``.

    Raises:
        ScriptError: if no drafted truck position passes the checks (the message says why).
    """
    import tempfile
    from pathlib import Path

    from .errors import ExcavatorPinError
    from .kinematics import workspace
    from .script import ScriptError, load_script
    from .truck import machine_footprint, placement_problems

    ws = workspace(model)
    kx, kz = ws.reach / 10.46, ws.dump_height / 6.98
    footprint = machine_footprint(model)
    origin = f"by draft_script from the workspace of {model.name}"
    shift, problem = 0.0, ""
    for _ in range(6):
        text, notes = draft_cycle(model, kx, kz, model.name, model.name, dump_shift=shift, origin=origin)
        truck = _truck_of(text)
        need = footprint.tail_radius + 0.5 * truck.box_width + _TAIL_GAP * kx - truck.distance
        if footprint.tail_radius <= 0 or truck.box_height <= footprint.upper_z[0]:
            need = 0.0
        if need > 1e-3 or placement_problems(truck, footprint):
            shift += max(need, 0.25 * kx)
            continue
        with tempfile.TemporaryDirectory(prefix="excavator-pin-draft-") as tmp:
            path = Path(tmp) / "cycle.toml"
            path.write_text(text)
            try:
                load_script(model, path)
            except ExcavatorPinError as exc:
                problem = str(exc).replace(str(path), "the drafted script")
            else:
                if shift > 0:
                    notes.append(
                        f"the lift and dump poses moved {shift:.2f} m outward to keep the truck clear of the machine"
                    )
                for note in notes:  # what build-model reports as "draft cycle: ..." warnings
                    log.warning("draft script: %s", note)
                return text
        shift += 0.25 * kx
    raise ScriptError(
        f"{model.name}: no drafted truck-loading script passes the checks: {problem or 'truck placement'}"
    )


def _truck_of(text: str):
    """The :class:`~excavator_pin.truck.Truck` of a drafted script's ``[truck]`` table."""
    import tomllib

    from .truck import Truck

    t = tomllib.loads(text)["truck"]
    return Truck(**{k: float(v) for k, v in t.items()})


def _table(header: tuple[str, ...], rows: list[tuple]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out


def readme_text(info: dict) -> str:
    """The model folder's README: files, structure, working range, where every number came from, checks.

    Args:
        info: ``name``, ``description``, ``source`` (sheet file name), ``figures`` (rows of figure, sheet,
            model, error %), ``mass`` (sheet, model, error %), ``sections``: title -> rows of (item, value,
            source), ``rules``: rule texts, ``checks``: design-check lines, ``warnings``, ``notes``
            (free text from the sheet), ``cycle_ok``: None or the draft cycle's problem.
    """
    src = info["source"]
    out = [
        f"# {info['name']}",
        "",
        f"{info['description']}.",
        "",
        f"**Generated** by `excavator-pin build-model {src} --out <this folder>` (do not edit the model files "
        "by hand: edit the sheet and build again). SI units: m, kg, kg m^2, rad (degrees where stated), Pa, "
        "m^3/s, W, N.",
        "Sources: **sheet** = the machine sheet (a brochure's figures), **sheet [pins]** / **sheet [masses]** = "
        "the sheet's optional design tables, **rule** = a design rule scaled from the shipped 30 t machine "
        "(listed below), **fit** = fitted so that the model's working range meets the sheet's.",
        "",
        "## Files",
        "",
        *_table(
            ("file", "what"),
            [
                (
                    "`excavator.urdf`",
                    "cut-open kinematic tree: 12 moving joints + the `bucket_tip` frame, primitive visuals",
                ),
                ("`loops.toml`", "the 4 cut pins (2 in-plane constraints each)"),
                (
                    "`machine.toml`",
                    "actuated joints, hydraulics, cylinders, swing drive, bucket (each value's source in its comment)",
                ),
                ("`cycle.toml`", f"the truck-loading cycle: {info.get('cycle_note', 'a draft')}"),
            ],
        ),
        "",
        "## Structure (the package's contract)",
        "",
        "Root link `undercarriage` (fixed, origin on the ground plane on the swing axis, z up); `swing` carries "
        "`upper_structure`; `boom_pivot` (A), `arm_pivot` (B), `bucket_pivot` (C) turn about -y (positive lifts "
        "+x toward +z); each cylinder is `<name>_cylinder_pivot` (barrel) and the prismatic `<name>_cylinder` "
        "whose coordinate is the stroke s = L - L_min; the bucket four-bar is `side_link_pivot` (F) and "
        "`h_link_pivot` (J). Cut pins: E (boom cylinder rod / boom), Q (arm cylinder rod / arm), J (bucket cylinder "
        "rod / side link), G (H-link / bucket). Passive joint ranges select the assembly branch.",
        "",
        "## Working range (computed from this model, `excavator-pin info`)",
        "",
        *_table(("figure", "sheet (m)", "model (m)", "error"), info["figures"]),
        "",
        f"Total mass: sheet {info['mass'][0]:,.1f} kg, model {info['mass'][1]:,.1f} kg ({info['mass'][2]:+.3f} %).",
        "",
        *([info["reach_note"], ""] if info.get("reach_note") else []),
    ]
    for title, rows in info["sections"].items():
        out += [f"## {title}", "", *_table(("item", "value", "source"), rows), ""]
    out += ["## Design rules", "", *[f"* **{k}**: {v}" for k, v in info["rules"].items()], ""]
    out += ["## Design checks (`excavator_pin.design.design_checks`)", "", "```text", *info["checks"], "```", ""]
    if info.get("forces"):
        out += [
            "Brochure forces (the sheet's `[forces]`) against the model's at relief (ISO 6015 style):",
            "",
            *_table(("force", "sheet (kN)", "model (kN)", "difference"), info["forces"]),
            "",
        ]
    if info.get("warnings"):
        out += ["## Warnings", "", *[f"* {w}" for w in info["warnings"]], ""]
    if info.get("cycle_problem"):
        out += ["## The draft cycle", "", f"It does not load as it is: {info['cycle_problem']}", ""]
    if info.get("notes"):
        out += ["## Notes (from the sheet)", "", info["notes"].strip(), ""]
    out += [
        "## Caveats",
        "",
        "Pin positions, strokes, masses and inertias are a consistent design from the sheet's figures and the "
        "rules above, not manufacturer data; masses and inertias are estimates (+-10-20 %). Collisions of the "
        "front with the undercarriage are not checked.",
        "",
    ]
    return "\n".join(out)
