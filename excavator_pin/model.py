"""Loading and validating an excavator model: URDF tree + loop closures + machine spec.

The format is in :mod:`excavator_pin.modelformat` (the tables and keys) and
:mod:`excavator_pin.specs` (the dataclasses); the checks that need no geometry
(unknown keys, roles, topology, contradicting hydraulic figures) in
:mod:`excavator_pin.modelchecks`; the planar assembly in
:mod:`excavator_pin.assembly`. The names this module used to define are re-exported.

A model folder holds three files (see ``models/excavator_30t/README.md``):

* ``excavator.urdf``: the cut-open kinematic tree (12 joints, 4 actuated);
* ``loops.toml``: the 4 cut pins, each as two links and a point on each;
* ``machine.toml``: hydraulics, swing drive, bucket geometry, actuated joints.

Units are SI throughout: m, kg, kg m^2, rad, Pa, m^2, m^3/s, W, N, N m. The
actuated coordinates are ``qa = [swing angle (rad), boom, arm, bucket cylinder
strokes (m)]``, a stroke being ``s = L - L_min`` with ``L`` the pin-to-pin length.

Planar joints rotate about ``-y`` of their parent so that a positive angle turns
+x toward +z; the front works in the x-z plane of the ``upper_structure`` link.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pinocchio as pin

from .assembly import (  # noqa: F401  (re-exported: kinematics and others import them from here)
    _ang,
    _check_stroke_box,
    _circles,
    _rot,
    _vang,
    _vcircles,
    _vrot,
    _vwrap,
    planar_configuration,
    planar_geometry,
)
from .conventions import check_conventions
from .errors import ModelError
from .fields import PLAUSIBLE, _check_urdf_structure, _Fields, _read_toml  # noqa: F401  (re-exported)
from .modelchecks import check_hydraulics, check_loop_keys, check_machine_keys, check_topology, read_roles
from .planar import planar_mechanism
from .specs import (  # noqa: F401  (re-exported: the format's names were defined here)
    CYLINDER_NAMES,
    FRAME_DEFAULTS,
    FRAME_ROLES,
    LOOP_KEYS,
    LOOP_POINT_MAX,
    MACHINE_KEYS,
    TOPOLOGY,
    BucketSpec,
    CylinderSpec,
    ExcavatorModel,
    HydraulicsSpec,
    LoopSpec,
    PlanarGeometry,
    SwingSpec,
)

__all__ = [
    "BucketSpec",
    "CylinderSpec",
    "ExcavatorModel",
    "HydraulicsSpec",
    "LoopSpec",
    "PlanarGeometry",
    "SwingSpec",
    "default_model_path",
    "load_model",
    "planar_configuration",
]

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------
def default_model_path() -> Path:
    """Folder of the shipped default model ``excavator_30t``.

    Looks inside the installed package first (wheel installs copy ``models/``
    to ``excavator_pin/models``), then at the source tree's top-level ``models/``.
    """
    found = shipped_model_path("excavator_30t")
    if found is None:
        here = Path(__file__).resolve().parent
        raise ModelError(
            f"the default model excavator_30t was not found in {here / 'models'} "
            f"nor {here.parent / 'models'}; reinstall excavator-pin"
        )
    return found


def shipped_model_path(name: str) -> Path | None:
    """Folder of the shipped model ``name`` (e.g. ``"excavator_20t"``), None when no shipped model has it.

    Looks inside the installed package first (``excavator_pin/models``), then at the source tree's
    top-level ``models/``.
    """
    if not name or Path(name).name != name:
        return None
    here = Path(__file__).resolve().parent
    for cand in (here / "models" / name, here.parent / "models" / name):
        if (cand / "machine.toml").is_file():
            return cand
    return None


def shipped_model_names() -> list[str]:
    """Names of the shipped models (sorted)."""
    here = Path(__file__).resolve().parent
    names = {c.name for base in (here / "models", here.parent / "models") if base.is_dir() for c in base.iterdir()}
    return sorted(n for n in names if shipped_model_path(n) is not None)


def load_model(path: str | Path | None = None) -> ExcavatorModel:
    """Load and validate an excavator model.

    Args:
        path: a model folder containing ``machine.toml``, or the path of a
            ``machine.toml``, or the name of a shipped model (``excavator_30t``,
            ``excavator_20t``, ``excavator_8t``) where no such path exists;
            ``None`` loads the shipped default ``excavator_30t``.

    Returns:
        The validated :class:`ExcavatorModel`.

    Raises:
        ModelError: on any invalid file, naming the file and the element: a
            missing joint or link named in a loop, a wrong constraint count for
            the number of actuated joints, a non-positive mass or area, a stroke
            range the loops cannot reach, an unknown table or key in
            ``machine.toml`` (the known keys are :data:`MACHINE_KEYS`), a bad
            ``[hydraulics] model`` or ``[circuit]`` value (checked here by
            :func:`~excavator_pin.circuitspec.circuit_spec`, naming the key and
            the expected range), etc.
    """
    if path is None:
        folder = default_model_path()
        machine_path = folder / "machine.toml"
    else:
        p = Path(path)
        if p.is_dir():
            folder, machine_path = p, p / "machine.toml"
            if not machine_path.is_file():
                raise ModelError(f"{p}: no machine.toml in this folder (expected a model folder or its machine.toml)")
        elif not p.exists():
            shipped = shipped_model_path(str(path))
            if shipped is None:
                raise ModelError(
                    f"{p}: no such model folder or machine.toml (shipped models, by name: "
                    f"{', '.join(shipped_model_names())})"
                )
            folder, machine_path = shipped, shipped / "machine.toml"
        else:
            folder, machine_path = p.parent, p
    machine = _read_toml(machine_path)
    check_machine_keys(machine_path, machine)
    mt = _Fields(machine_path, machine.get("machine", {}), "machine")
    if "machine" not in machine:
        raise ModelError(f"{machine_path}: missing table [machine]")
    urdf_path = folder / mt.string("urdf", "excavator.urdf")
    loops_path = folder / mt.string("loops", "loops.toml")
    if not urdf_path.is_file():
        raise ModelError(f"{urdf_path}: URDF file not found (named by {machine_path} [machine] urdf)")
    link_masses = _check_urdf_structure(urdf_path)
    try:
        model = pin.buildModelFromUrdf(str(urdf_path))
    except (ValueError, RuntimeError) as exc:
        raise ModelError(f"{urdf_path}: Pinocchio cannot parse it: {exc}") from None
    for j in range(1, model.njoints):
        if model.joints[j].nq != 1 or model.joints[j].nv != 1:
            raise ModelError(
                f"{urdf_path}: joint {model.names[j]!r}: every moving joint must have one coordinate "
                "(use 'revolute' with limits, not 'continuous')"
            )

    roles = read_roles(machine_path, machine, loops_path)

    # ---- loops ---------------------------------------------------------------
    if not loops_path.is_file():
        raise ModelError(f"{loops_path}: loop file not found (named by {machine_path} [machine] loops)")
    loops_doc = _read_toml(loops_path)
    check_loop_keys(loops_path, loops_doc)
    ct = _Fields(loops_path, loops_doc.get("closure", {}), "closure")
    plane_link = ct.string("plane_link", roles.get("plane_link", FRAME_DEFAULTS["plane_link"]))
    if "plane_link" in roles and plane_link != roles["plane_link"]:
        raise ModelError(
            f"{loops_path}: [closure] plane_link {plane_link!r} differs from {machine_path.name} [roles] "
            f"plane_link {roles['plane_link']!r}"
        )
    roles["plane_link"] = plane_link
    plane_axes = tuple(int(a) for a in ct.vector("plane_axes"))
    if len(plane_axes) != 2 or any(a not in (0, 1, 2) for a in plane_axes) or plane_axes[0] == plane_axes[1]:
        raise ModelError(f"{loops_path}: [closure] plane_axes must be two distinct axes out of 0, 1, 2")
    if not model.existBodyName(plane_link):
        raise ModelError(f"{loops_path}: [closure] plane_link {plane_link!r} is not a link of {urdf_path.name}")
    raw_loops = loops_doc.get("loop", [])
    if not isinstance(raw_loops, list) or not raw_loops:
        raise ModelError(f"{loops_path}: no [[loop]] tables")
    loop_defs = []
    for k, lp in enumerate(raw_loops):
        lf = _Fields(loops_path, lp, f"loop {k + 1}")
        name = lf.string("name")
        lf.where = f"loop {name!r}"
        d = {"name": name}
        for side in ("a", "b"):
            lname = lf.string(f"link_{side}")
            if not model.existBodyName(lname):
                raise ModelError(
                    f"{loops_path}: [loop {name!r}] link_{side} {lname!r} is not a link of {urdf_path.name}"
                )
            d[f"link_{side}"] = lname
            d[f"point_{side}"] = lf.vector(f"point_{side}", 3)
            if np.max(np.abs(d[f"point_{side}"])) > LOOP_POINT_MAX:
                raise lf._err(
                    f"point_{side}",
                    f"{d[f'point_{side}'].tolist()} is more than {LOOP_POINT_MAX:g} m from the link frame "
                    "(SI units: m; mm given?)",
                )
        loop_defs.append(d)
    loops = []
    for d in loop_defs:
        fids = []
        for side in ("a", "b"):
            body = model.frames[model.getFrameId(d[f"link_{side}"], pin.FrameType.BODY)]
            placement = body.placement * pin.SE3(np.eye(3), d[f"point_{side}"])
            fid = model.addFrame(
                pin.Frame(f"loop_{d['name']}_{side}", body.parentJoint, placement, pin.FrameType.OP_FRAME)
            )
            fids.append(fid)
        loops.append(LoopSpec(d["name"], d["link_a"], d["point_a"], d["link_b"], d["point_b"], fids[0], fids[1]))

    # ---- actuation and constraint count -------------------------------------
    actuated = mt.get("actuated")
    if not isinstance(actuated, list) or not all(isinstance(a, str) for a in actuated):
        raise ModelError(f"{machine_path}: [machine] field 'actuated': expected a list of joint names")
    for a in actuated:
        if not model.existJointName(a):
            raise ModelError(f"{machine_path}: [machine] actuated joint {a!r} is not a joint of {urdf_path.name}")
    n_moving = model.njoints - 1
    nc = len(loops) * len(plane_axes)
    if n_moving - nc != len(actuated):
        raise ModelError(
            f"{loops_path}: {len(loops)} loops x {len(plane_axes)} in-plane constraints = {nc} constraints on "
            f"{n_moving} joints leave {n_moving - nc} degrees of freedom, but {machine_path.name} names "
            f"{len(actuated)} actuated joints"
        )
    check_topology(urdf_path, machine_path, model, roles)
    want = [roles[r] for r in ("swing", "boom_cylinder", "arm_cylinder", "bucket_cylinder")]
    if list(actuated) != want:
        raise ModelError(
            f"{machine_path}: [machine] field 'actuated': expected the joints of the roles swing, boom_cylinder, "
            f"arm_cylinder, bucket_cylinder in that order, {want}, got {actuated}"
        )

    idx_a = np.array([model.joints[model.getJointId(a)].idx_q for a in actuated], dtype=int)
    idx_p = np.array(sorted(set(range(model.nq)) - set(idx_a.tolist())), dtype=int)
    passive = tuple(model.names[j] for j in range(1, model.njoints) if model.joints[j].idx_q in set(idx_p.tolist()))

    # ---- machine specs -------------------------------------------------------
    ht = _Fields(machine_path, machine.get("hydraulics", {}), "hydraulics")
    hydraulics = HydraulicsSpec(
        relief_pressure=ht.plausible("hydraulics", "relief_pressure"),
        pump_count=int(ht.number("pump_count")),
        pump_flow=ht.plausible("hydraulics", "pump_flow"),
        max_total_flow=ht.plausible("hydraulics", "max_total_flow"),
        power_limit=ht.plausible("hydraulics", "power_limit"),
        engine_power=ht.plausible("hydraulics", "engine_power", 0.0),
    )
    st = _Fields(machine_path, machine.get("swing", {}), "swing")
    swing = SwingSpec(
        joint=st.string("joint"),
        max_torque=st.plausible("swing", "max_torque"),
        max_speed=st.plausible("swing", "max_speed"),
        max_flow=st.plausible("swing", "max_flow"),
        relief_pressure=st.plausible("swing", "relief_pressure"),
        motor_displacement=st.plausible("swing", "motor_displacement"),
        reduction=st.plausible("swing", "reduction"),
    )
    check_hydraulics(machine_path, hydraulics)
    if swing.joint != actuated[0]:
        raise ModelError(f"{machine_path}: [swing] joint {swing.joint!r} must be the first actuated joint")
    raw_cyl = machine.get("cylinder", [])
    cylinders = []
    for k, c in enumerate(raw_cyl if isinstance(raw_cyl, list) else []):
        cf = _Fields(machine_path, c, f"cylinder {k + 1}")
        name = cf.string("name")
        cf.where = f"cylinder {name!r}"
        spec = CylinderSpec(
            name=name,
            joint=cf.string("joint"),
            count=int(cf.number("count")),
            bore=cf.plausible("cylinder", "bore"),
            rod=cf.plausible("cylinder", "rod"),
            head_area=cf.number("head_area"),
            rod_area=cf.number("rod_area"),
            length_min=cf.plausible("cylinder", "length_min"),
            length_max=cf.plausible("cylinder", "length_max"),
            max_flow=cf.plausible("cylinder", "max_flow"),
        )
        if spec.rod >= spec.bore:
            raise cf._err("rod", f"rod diameter {spec.rod} m must be smaller than the bore {spec.bore} m")
        head = spec.count * math.pi * spec.bore**2 / 4
        annulus = spec.count * math.pi * (spec.bore**2 - spec.rod**2) / 4
        for key, val, ref in (("head_area", spec.head_area, head), ("rod_area", spec.rod_area, annulus)):
            if abs(val - ref) > 1e-3 * ref:
                raise cf._err(key, f"{val} m2 disagrees with count, bore and rod ({ref:.9f} m2)")
        if spec.length_max <= spec.length_min:
            raise cf._err("length_max", f"must exceed length_min = {spec.length_min} m")
        if not model.existJointName(spec.joint):
            raise cf._err("joint", f"{spec.joint!r} is not a joint of {urdf_path.name}")
        jid = model.getJointId(spec.joint)
        if model.joints[jid].shortname() != "JointModelPX":
            raise cf._err("joint", f"{spec.joint!r} must be a prismatic joint along its parent's x axis")
        offset = model.jointPlacements[jid].translation
        if abs(offset[0] - spec.length_min) > 1e-6 or np.linalg.norm(offset[1:]) > 1e-9:
            raise ModelError(
                f"{urdf_path}: joint {spec.joint!r}: origin must be at x = length_min = {spec.length_min} m "
                f"of {machine_path.name} (so that the coordinate is the stroke), got {offset.tolist()}"
            )
        if (
            abs(model.upperPositionLimit[model.joints[jid].idx_q] - spec.stroke) > 1e-6
            or abs(model.lowerPositionLimit[model.joints[jid].idx_q]) > 1e-9
        ):
            raise ModelError(
                f"{urdf_path}: joint {spec.joint!r}: limits must be [0, {spec.stroke:.6f}] m "
                f"(length_max - length_min of {machine_path.name})"
            )
        cylinders.append(spec)
    if [c.name for c in cylinders] != list(CYLINDER_NAMES):
        raise ModelError(f"{machine_path}: expected [[cylinder]] tables named {list(CYLINDER_NAMES)} in that order")
    if [c.joint for c in cylinders] != list(actuated[1:]):
        raise ModelError(f"{machine_path}: cylinder joints {[c.joint for c in cylinders]} must equal actuated[1:]")

    bt = _Fields(machine_path, machine.get("bucket", {}), "bucket")
    outline = np.asarray(bt.get("outline"), dtype=float) if isinstance(bt.get("outline"), list) else None
    if outline is None or outline.ndim != 2 or outline.shape[1] != 2 or outline.shape[0] < 3:
        raise ModelError(f"{machine_path}: [bucket] field 'outline': expected a list of at least 3 [x, z] points")
    bucket = BucketSpec(
        width=bt.plausible("bucket", "width"),
        inner_width=bt.plausible("bucket", "inner_width"),
        capacity=bt.plausible("bucket", "capacity"),
        struck_capacity=bt.plausible("bucket", "struck_capacity"),
        outline=outline,
        soil_centroid=bt.vector("soil_centroid", 3),
        soil_gyration=bt.vector("soil_gyration", 3),
        soil_density=bt.plausible("bucket", "soil_density"),
    )
    if bucket.struck_capacity > bucket.capacity * (1 + 1e-9):
        raise bt._err(
            "struck_capacity",
            f"{bucket.struck_capacity:g} m3 is more than the heaped capacity {bucket.capacity:g} m3 (capacity)",
        )
    if bucket.inner_width > bucket.width * (1 + 1e-9):
        raise bt._err("inner_width", f"{bucket.inner_width:g} m is more than the outside width {bucket.width:g} m")
    if np.any(bucket.soil_gyration <= 0):
        raise ModelError(f"{machine_path}: [bucket] field 'soil_gyration': entries must be positive")

    for key in ("tip_frame", "bucket_link"):
        given = mt.string(key, roles.get(key, FRAME_DEFAULTS[key]))
        if key in roles and given != roles[key]:
            raise ModelError(f"{machine_path}: [machine] {key} {given!r} differs from [roles] {key} {roles[key]!r}")
        roles[key] = given
    tip_name, bucket_link = roles["tip_frame"], roles["bucket_link"]
    if not model.existFrame(tip_name):
        raise ModelError(f"{machine_path}: [machine] tip_frame {tip_name!r} is not a frame of {urdf_path.name}")
    if not model.existBodyName(bucket_link):
        raise ModelError(f"{machine_path}: [machine] bucket_link {bucket_link!r} is not a link of {urdf_path.name}")
    tip_frame = model.getFrameId(tip_name)
    bucket_frame = model.getFrameId(bucket_link, pin.FrameType.BODY)

    # ---- planar geometry for the closed-form seed -------------------------
    geometry = planar_geometry(model, loops, cylinders, urdf_path, loops_path, tip_frame, roles)

    total_mass = float(sum(link_masses.values()))
    operating_mass = mt.number("operating_mass", total_mass)
    if abs(total_mass - operating_mass) > 5e-3 * operating_mass:
        raise ModelError(
            f"{urdf_path}: link masses sum to {total_mass:.1f} kg but {machine_path.name} [machine] "
            f"operating_mass is {operating_mass:.1f} kg"
        )

    exc = ExcavatorModel(
        name=mt.string("name", folder.name),
        folder=folder,
        urdf_path=urdf_path,
        pin_model=model,
        pin_data=model.createData(),
        actuated_joints=tuple(actuated),
        passive_joints=passive,
        idx_a=idx_a,
        idx_p=idx_p,
        loops=tuple(loops),
        plane_frame=model.getFrameId(plane_link, pin.FrameType.BODY),
        plane_axes=plane_axes,
        hydraulics=hydraulics,
        swing=swing,
        bucket=bucket,
        cylinders=tuple(cylinders),
        geometry=geometry,
        q_lower=model.lowerPositionLimit.copy(),
        q_upper=model.upperPositionLimit.copy(),
        tip_frame=tip_frame,
        bucket_frame=bucket_frame,
        total_mass=total_mass,
        operating_mass=operating_mass,
        description=mt.string("description", ""),
        roles=roles,
        _extra={"link_masses": link_masses, "machine_path": machine_path, "loops_path": loops_path},
    )
    check_conventions(exc, machine_path, loops_path)
    _check_stroke_box(exc, loops_path, machine_path)
    frames = [lp.frame_a for lp in exc.loops] + [lp.frame_b for lp in exc.loops] + [tip_frame]
    try:
        exc._extra["planar"] = planar_mechanism(model, exc.plane_frame, frames, idx_a, idx_p, len(exc.loops))
    except ModelError as e:
        raise ModelError(f"{urdf_path} with {loops_path}: {e}") from None
    from .circuitspec import circuit_spec

    circuit_spec(exc)  # [hydraulics] model and every [circuit] value checked now, not on first use (cached)
    log.debug("loaded model %s from %s", exc.name, folder)
    return exc
