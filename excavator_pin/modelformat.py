"""The model folder's file format: its files, their tables and keys, the backhoe topology.

A model folder holds three files (see ``models/excavator_30t/README.md`` and ``docs/model-format.md``):

* ``excavator.urdf``: the cut-open kinematic tree (12 joints, 4 actuated) with the backhoe
  topology :data:`TOPOLOGY`;
* ``loops.toml``: the 4 cut pins, each as two links and a point on each:

  - ``[closure]``: ``plane_link`` (the link whose axes the loop residuals are expressed in) and
    ``plane_axes`` (the two axes of ``plane_link`` kept, x = 0, y = 1, z = 2; the arm works in x-z,
    so ``[0, 2]``);
  - ``[[loop]]``: ``name``, ``link_a``, ``point_a`` (3 numbers, m, in ``link_a``'s frame),
    ``link_b``, ``point_b``; the loops ``boom_cylinder``, ``arm_cylinder``, ``bucket_cylinder``
    and ``bucket_fourbar`` are expected.

* ``machine.toml`` (the keys of each table are :data:`MACHINE_KEYS`; anything else is refused):

  - ``[machine]``: ``name``, ``description``, ``urdf``, ``loops`` (file names), ``operating_mass``
    (kg, checked against the URDF), ``actuated`` (joint names in the order of qa), ``tip_frame``,
    ``bucket_link``;
  - ``[hydraulics]``: :class:`~excavator_pin.specs.HydraulicsSpec` (Pa, m^3/s, W) and
    ``model = "circuit" | "table1"`` (the hydraulics the planner uses; read by
    :mod:`excavator_pin.circuitspec`, default ``"table1"``);
  - ``[circuit]`` (optional): the circuit model's parameters, :mod:`excavator_pin.circuitspec`;
  - ``[[cylinder]]`` x 3 (boom, arm, bucket): :class:`~excavator_pin.specs.CylinderSpec` (m, m^2, m^3/s);
  - ``[swing]``: :class:`~excavator_pin.specs.SwingSpec` (N m, rad/s, m^3/s, Pa, m^3/rev);
  - ``[bucket]``: :class:`~excavator_pin.specs.BucketSpec` (m, m^3, kg/m^3);
  - ``[roles]`` (optional): the URDF's own names for the roles: each joint role of :data:`TOPOLOGY`
    (``swing = "slew"``, ...) and the frame roles :data:`FRAME_ROLES`; a role not given keeps its
    own name (``tip_frame`` / ``bucket_link`` may also stay in ``[machine]``, ``plane_link`` in
    ``loops.toml``). The tree must have the backhoe topology :data:`TOPOLOGY` in these names.

Units are SI throughout: m, kg, kg m^2, rad, Pa, m^2, m^3/s, W, N, N m. The
actuated coordinates are ``qa = [swing angle (rad), boom, arm, bucket cylinder
strokes (m)]``, a stroke being ``s = L - L_min`` with ``L`` the pin-to-pin length.

Planar joints rotate about ``-y`` of their parent so that a positive angle turns
+x toward +z; the front works in the x-z plane of the ``upper_structure`` link.

The values read from these files become the specification dataclasses of
:mod:`excavator_pin.specs` (which re-exports the names of this module);
:mod:`excavator_pin.model` reads and checks the files.
"""

from __future__ import annotations

__all__ = [
    "CYLINDER_NAMES",
    "FRAME_DEFAULTS",
    "FRAME_ROLES",
    "LOOP_KEYS",
    "LOOP_POINT_MAX",
    "MACHINE_KEYS",
    "TOPOLOGY",
]

#: The backhoe tree topology the closed-form seed and the kinematic conventions rely on:
#: joint role -> parent joint role (``None`` = the fixed root link). The roles are also the default
#: URDF joint names; ``[roles]`` of ``machine.toml`` maps them to other names.
TOPOLOGY: dict[str, str | None] = {
    "swing": None,
    "boom_pivot": "swing",
    "boom_cylinder_pivot": "swing",
    "boom_cylinder": "boom_cylinder_pivot",
    "arm_pivot": "boom_pivot",
    "arm_cylinder_pivot": "boom_pivot",
    "arm_cylinder": "arm_cylinder_pivot",
    "bucket_pivot": "arm_pivot",
    "bucket_cylinder_pivot": "arm_pivot",
    "bucket_cylinder": "bucket_cylinder_pivot",
    "side_link_pivot": "arm_pivot",
    "h_link_pivot": "side_link_pivot",
}
CYLINDER_NAMES = ("boom", "arm", "bucket")
#: The frame roles of ``[roles]``: the cutting-edge frame, the bucket link, the link whose x-z plane holds the loops.
FRAME_ROLES = ("tip_frame", "bucket_link", "plane_link")
#: The default names of the frame roles.
FRAME_DEFAULTS = {"tip_frame": "bucket_tip", "bucket_link": "bucket", "plane_link": "upper_structure"}

#: The keys of each table of ``machine.toml`` (anything else is refused: a typo
#: would otherwise silently fall back to a default or be ignored).
MACHINE_KEYS: dict[str, tuple[str, ...]] = {
    "machine": (
        "name",
        "description",
        "urdf",
        "loops",
        "operating_mass",
        "actuated",
        "tip_frame",
        "bucket_link",
    ),
    "hydraulics": (
        "relief_pressure",
        "pump_count",
        "pump_flow",
        "max_total_flow",
        "power_limit",
        "engine_power",
        "model",
    ),
    "cylinder": (
        "name",
        "joint",
        "count",
        "bore",
        "rod",
        "head_area",
        "rod_area",
        "length_min",
        "length_max",
        "max_flow",
    ),
    "swing": ("joint", "max_torque", "max_speed", "max_flow", "relief_pressure", "motor_displacement", "reduction"),
    "bucket": (
        "width",
        "inner_width",
        "capacity",
        "struck_capacity",
        "outline",
        "soil_centroid",
        "soil_gyration",
        "soil_density",
    ),
    "roles": (*TOPOLOGY, *FRAME_ROLES),
    "circuit": (
        "engine_speed",
        "torque_fraction",
        "pump_torque_limit",
        "pump_displacement",
        "pump_volumetric_efficiency",
        "pump_mechanical_efficiency",
        "motor_volumetric_efficiency",
        "ls_margin",
        "port_relief",
        "return_pressure",
        "meter_out_loss",
        "pumps",
        "spool_flow",
        "regeneration",
        "regen_cutoff",
        "regen_loss",
        "friction_coulomb",
        "friction_viscous",
        "stribeck_ratio",
        "stribeck_velocity",
        "swing_friction",
        "cushion_length",
        "cushion_factor",
        "bsfc",
        "sharing",
        "priority",
    ),
}

#: loop pin points (m, in their link's frame) farther than this from the frame are refused (mm given?)
LOOP_POINT_MAX = 30.0
LOOP_KEYS = {"closure": ("plane_link", "plane_axes"), "loop": ("name", "link_a", "point_a", "link_b", "point_b")}
