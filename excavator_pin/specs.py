"""The excavator model's specification dataclasses and the loaded model, :class:`ExcavatorModel`.

The files of a model folder, their tables and keys and the backhoe topology
are :mod:`excavator_pin.modelformat` (``excavator.urdf``, ``loops.toml``,
``machine.toml``; the names :data:`TOPOLOGY`, :data:`MACHINE_KEYS`,
:data:`LOOP_KEYS`, ... are re-exported here). Each table of ``machine.toml``
becomes one frozen dataclass: ``[hydraulics]`` :class:`HydraulicsSpec` (Pa,
m^3/s, W), ``[[cylinder]]`` x 3 :class:`CylinderSpec` (m, m^2, m^3/s),
``[swing]`` :class:`SwingSpec` (N m, rad/s, m^3/s, Pa, m^3/rev), ``[bucket]``
:class:`BucketSpec` (m, m^3, kg/m^3); a cut pin of ``loops.toml`` is a
:class:`LoopSpec` and the pin points in the plane are :class:`PlanarGeometry`.

Units are SI throughout: m, kg, kg m^2, rad, Pa, m^2, m^3/s, W, N, N m. The
actuated coordinates are ``qa = [swing angle (rad), boom, arm, bucket cylinder
strokes (m)]``, a stroke being ``s = L - L_min`` with ``L`` the pin-to-pin length.

Planar joints rotate about ``-y`` of their parent so that a positive angle turns
+x toward +z; the front works in the x-z plane of the ``upper_structure`` link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .errors import ModelError
from .modelformat import (  # noqa: F401  (re-exported: the model format's names were defined here)
    CYLINDER_NAMES,
    FRAME_DEFAULTS,
    FRAME_ROLES,
    LOOP_KEYS,
    LOOP_POINT_MAX,
    MACHINE_KEYS,
    TOPOLOGY,
)

__all__ = [
    "BucketSpec",
    "CylinderSpec",
    "ExcavatorModel",
    "HydraulicsSpec",
    "LoopSpec",
    "PlanarGeometry",
    "SwingSpec",
]


# --------------------------------------------------------------------------
# Specifications (frozen dataclasses)
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class CylinderSpec:
    """One hydraulic cylinder function (possibly several cylinders in parallel).

    Attributes:
        name: ``"boom"``, ``"arm"`` or ``"bucket"``.
        joint: name of the prismatic URDF joint whose coordinate is the stroke.
        count: number of physical cylinders acting in parallel.
        bore: piston diameter (m).
        rod: rod diameter (m).
        head_area: head-side area of all ``count`` cylinders (m^2).
        rod_area: rod-side (annulus) area of all cylinders (m^2).
        length_min: pin-to-pin length fully retracted (m).
        length_max: pin-to-pin length fully extended (m).
        max_flow: largest flow the valve section receives (m^3/s).
    """

    name: str
    joint: str
    count: int
    bore: float
    rod: float
    head_area: float
    rod_area: float
    length_min: float
    length_max: float
    max_flow: float

    @property
    def stroke(self) -> float:
        """Usable stroke ``length_max - length_min`` (m)."""
        return self.length_max - self.length_min


@dataclass(frozen=True)
class HydraulicsSpec:
    """Pump and relief figures.

    Attributes:
        relief_pressure: main relief pressure P_max (Pa).
        pump_count: number of main pumps.
        pump_flow: flow of one pump (m^3/s).
        max_total_flow: total pump flow Q_max (m^3/s).
        power_limit: hydraulic power available W_max (W).
        engine_power: rated engine power (W), informative.
    """

    relief_pressure: float
    pump_count: int
    pump_flow: float
    max_total_flow: float
    power_limit: float
    engine_power: float


@dataclass(frozen=True)
class SwingSpec:
    """Swing drive limits.

    Attributes:
        joint: name of the swing joint.
        max_torque: swing motor torque limit at the upper structure (N m).
        max_speed: swing speed limit (rad/s).
        max_flow: flow available to the swing motor (m^3/s).
        relief_pressure: swing circuit relief pressure (Pa).
        motor_displacement: swing motor displacement (m^3 per motor revolution).
        reduction: motor revolutions per revolution of the upper structure.
    """

    joint: str
    max_torque: float
    max_speed: float
    max_flow: float
    relief_pressure: float
    motor_displacement: float
    reduction: float

    @property
    def volume_per_radian(self) -> float:
        """Oil volume the swing motor takes per radian of swing (m^3/rad)."""
        return self.motor_displacement * self.reduction / (2 * math.pi)


@dataclass(frozen=True)
class BucketSpec:
    """Bucket geometry.

    Attributes:
        width: outside width w (m), used by the soil model and outline checks.
        inner_width: inside width (m).
        capacity: heaped capacity (m^3).
        struck_capacity: struck capacity (m^3).
        outline: (K, 2) outline polygon in the bucket frame, (x, z) in m, the
            tip first.
        soil_centroid: (3,) soil centroid in the bucket frame (m).
        soil_gyration: (3,) payload inertia about its centroid per kg (m^2),
            bucket-frame axes (Ixx/m, Iyy/m, Izz/m).
        soil_density: soil density assumed for a full bucket (kg/m^3).
    """

    width: float
    inner_width: float
    capacity: float
    struck_capacity: float
    outline: np.ndarray
    soil_centroid: np.ndarray
    soil_gyration: np.ndarray
    soil_density: float


@dataclass(frozen=True)
class LoopSpec:
    """One cut pin: a point on ``link_a`` must coincide with a point on ``link_b``.

    Attributes:
        name: loop name (e.g. ``"boom_cylinder"``).
        link_a, link_b: URDF link names.
        point_a, point_b: (3,) pin points in the respective link frames (m).
        frame_a, frame_b: ids of the Pinocchio operational frames added at the
            two pin points (``loop_<name>_a`` / ``loop_<name>_b``).
    """

    name: str
    link_a: str
    point_a: np.ndarray
    link_b: str
    point_b: np.ndarray
    frame_a: int
    frame_b: int


@dataclass(frozen=True)
class PlanarGeometry:
    """Pin points of the linkage in the plane (x, z) of each body frame (m).

    Extracted from the URDF and the loop file at load time; used by the
    closed-form seed of the loop closure and by the inverse kinematics.
    Upper-structure frame: ``A`` boom foot, ``D`` boom-cylinder base. Boom frame:
    ``B`` arm pin, ``E`` boom-cylinder rod pin, ``P`` arm-cylinder base. Arm
    frame: ``C`` bucket pin, ``Q`` arm-cylinder rod pin, ``U`` bucket-cylinder
    base, ``F`` side-link pivot. ``J_side``: the H-link pin on the side link;
    ``G_h``: the bucket pin on the H-link; ``G_b``: the H-link pin on the bucket;
    ``T``: the tooth tip on the bucket. ``length_offset``: (3,) pin-to-pin
    length of each cylinder at zero stroke (m).
    """

    A: np.ndarray
    D: np.ndarray
    B: np.ndarray
    E: np.ndarray
    P: np.ndarray
    C: np.ndarray
    Q: np.ndarray
    U: np.ndarray
    F: np.ndarray
    J_side: np.ndarray
    G_h: np.ndarray
    G_b: np.ndarray
    T: np.ndarray
    length_offset: np.ndarray


# --------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------
@dataclass(eq=False)
class ExcavatorModel:
    """A loaded, validated excavator: Pinocchio tree, loops and machine spec.

    Build it with :func:`load_model`. Attributes are read-only by convention.

    Attributes:
        name: machine name.
        folder: the model folder.
        urdf_path: path of the URDF.
        pin_model: Pinocchio model of the cut-open tree (with the loop pin
            frames ``loop_<name>_a/b`` added).
        pin_data: a Pinocchio data for ``pin_model`` used internally.
        actuated_joints: names of the actuated joints, in the order of ``qa``.
        passive_joints: names of the passive joints, in Pinocchio's q order.
        idx_a: (na,) indices of the actuated joints in q (= in v).
        idx_p: (nq - na,) indices of the passive joints in q.
        loops: the loop closures.
        plane_frame: id of the frame whose x-z plane contains the loops.
        plane_axes: axes (of ``plane_frame``) kept from each loop residual.
        hydraulics, swing, bucket: machine specifications.
        cylinders: the three cylinder specifications (boom, arm, bucket).
        geometry: the planar pin-point geometry.
        q_lower, q_upper: (nq,) joint ranges from the URDF; for passive joints
            they define the assembly branch.
        tip_frame: id of the ``bucket_tip`` frame.
        bucket_frame: id of the bucket body frame.
        total_mass: sum of all link masses including the fixed root (kg).
        operating_mass: operating mass given in the machine file (kg).
        roles: role -> the URDF's name, for every joint role of :data:`TOPOLOGY` and the frame roles
            :data:`FRAME_ROLES` (``[roles]`` of ``machine.toml``; the defaults are the role names).
    """

    name: str
    folder: Path
    urdf_path: Path
    pin_model: pin.Model
    pin_data: pin.Data
    actuated_joints: tuple[str, ...]
    passive_joints: tuple[str, ...]
    idx_a: np.ndarray
    idx_p: np.ndarray
    loops: tuple[LoopSpec, ...]
    plane_frame: int
    plane_axes: tuple[int, ...]
    hydraulics: HydraulicsSpec
    swing: SwingSpec
    bucket: BucketSpec
    cylinders: tuple[CylinderSpec, ...]
    geometry: PlanarGeometry
    q_lower: np.ndarray
    q_upper: np.ndarray
    tip_frame: int
    bucket_frame: int
    total_mass: float
    operating_mass: float
    description: str = ""
    roles: dict[str, str] = field(default_factory=dict)
    _extra: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def nq(self) -> int:
        """Number of tree coordinates (= nv, every joint has one DoF)."""
        return self.pin_model.nq

    @property
    def nv(self) -> int:
        """Number of tree velocities."""
        return self.pin_model.nv

    @property
    def na(self) -> int:
        """Number of actuated coordinates (4)."""
        return len(self.actuated_joints)

    @property
    def nc(self) -> int:
        """Number of scalar loop constraints (2 per planar loop)."""
        return len(self.loops) * len(self.plane_axes)

    @property
    def stroke_limits(self) -> np.ndarray:
        """(3, 2) stroke range [0, L_max - L_min] of boom, arm, bucket cylinders (m)."""
        return np.array([[0.0, c.stroke] for c in self.cylinders])

    @property
    def qa_lower(self) -> np.ndarray:
        """(na,) lower bounds of qa: swing (rad), strokes (m)."""
        return self.q_lower[self.idx_a].copy()

    @property
    def qa_upper(self) -> np.ndarray:
        """(na,) upper bounds of qa: swing (rad), strokes (m)."""
        return self.q_upper[self.idx_a].copy()

    @property
    def qa_mid(self) -> np.ndarray:
        """(na,) mid-range actuated coordinates with zero swing."""
        mid = 0.5 * (self.qa_lower + self.qa_upper)
        mid[0] = 0.0
        return mid

    def joint_name(self, role: str) -> str:
        """The URDF joint name of a joint role of :data:`TOPOLOGY` (or ``role`` itself if not a role)."""
        return self.roles.get(role, role)

    def joint_index(self, name: str) -> int:
        """Index in q (and v) of a 1-DoF joint: a role of :data:`TOPOLOGY` (resolved through
        :attr:`roles`, roles first) or the URDF's joint name."""
        name = self.joint_name(name)
        if not self.pin_model.existJointName(name):
            raise ModelError(f"{self.urdf_path}: no joint named {name!r}")
        return self.pin_model.joints[self.pin_model.getJointId(name)].idx_q

    def loop_constraint_models(self) -> pin.StdVec_RigidConstraintModel:
        """Loop closures as Pinocchio constraint models for ``pin.constraintDynamics``.

        Each cut pin is a ``CONTACT_3D`` constraint (the point on ``link_a``
        equals the point on ``link_b``) in ``LOCAL_WORLD_ALIGNED``. For the planar
        linkage one of the 3 rows is redundant; use ``pin.ProximalSettings`` with
        ``mu > 0`` (e.g. 1e-9) to regularise it.

        Returns:
            A new ``pin.StdVec_RigidConstraintModel`` with one model per loop.
        """
        models = pin.StdVec_RigidConstraintModel()
        m = self.pin_model
        for lp in self.loops:
            fa, fb = m.frames[lp.frame_a], m.frames[lp.frame_b]
            cm = pin.RigidConstraintModel(
                pin.ContactType.CONTACT_3D,
                m,
                fa.parentJoint,
                fa.placement,
                fb.parentJoint,
                fb.placement,
                pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
            )
            cm.name = lp.name
            models.append(cm)
        return models

    def cylinder(self, name: str) -> CylinderSpec:
        """The cylinder specification named ``name`` (boom, arm or bucket)."""
        for c in self.cylinders:
            if c.name == name:
                return c
        raise ModelError(f"{self.folder}: no cylinder named {name!r}")

    def summary(self) -> dict[str, Any]:
        """A JSON-serialisable summary of the machine (SI units)."""
        masses = {}
        for i in range(1, self.pin_model.njoints):
            masses[self.pin_model.names[i]] = float(self.pin_model.inertias[i].mass)
        return {
            "name": self.name,
            "description": self.description,
            "folder": str(self.folder),
            "total_mass_kg": self.total_mass,
            "operating_mass_kg": self.operating_mass,
            "link_masses_kg": self._extra.get("link_masses", {}),
            "joints": {"nq": self.nq, "na": self.na, "loops": len(self.loops), "constraints": self.nc},
            "actuated_joints": list(self.actuated_joints),
            "qa_lower": self.qa_lower.tolist(),
            "qa_upper": self.qa_upper.tolist(),
            "cylinders": {
                c.name: {
                    "count": c.count,
                    "bore_m": c.bore,
                    "rod_m": c.rod,
                    "head_area_m2": c.head_area,
                    "rod_area_m2": c.rod_area,
                    "length_min_m": c.length_min,
                    "length_max_m": c.length_max,
                    "stroke_m": c.stroke,
                    "push_force_at_relief_N": c.head_area * self.hydraulics.relief_pressure,
                    "pull_force_at_relief_N": c.rod_area * self.hydraulics.relief_pressure,
                    "max_flow_m3_s": c.max_flow,
                }
                for c in self.cylinders
            },
            "hydraulics": {
                "relief_pressure_Pa": self.hydraulics.relief_pressure,
                "max_total_flow_m3_s": self.hydraulics.max_total_flow,
                "power_limit_W": self.hydraulics.power_limit,
                "engine_power_W": self.hydraulics.engine_power,
            },
            "swing": {
                "max_torque_Nm": self.swing.max_torque,
                "max_speed_rad_s": self.swing.max_speed,
            },
            "bucket": {
                "width_m": self.bucket.width,
                "capacity_m3": self.bucket.capacity,
                "soil_centroid_m": self.bucket.soil_centroid.tolist(),
            },
        }
