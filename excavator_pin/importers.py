"""``import``: our model folder from a user's MJCF (loops as ``<connect>``) or cut-open URDF and a role map.

:func:`import_model` reads the role map (``roles.toml``, ``docs/import-format.md``,
:mod:`excavator_pin.import_roles`: which of the user's joints plays which of our 12 roles, the tip, the loop
cuts, the machine data a robot file does not carry), reads the source (:mod:`excavator_pin.import_mjcf` for
MJCF, Pinocchio's URDF parser plus the role map's loop pairs for URDF), converts it to our conventions and
link names (:mod:`excavator_pin.import_frames`), keeping the user's joint names (``excavator.urdf``;
``[roles]`` in ``machine.toml`` names each joint's role), writes ``excavator.urdf``, ``loops.toml``,
``machine.toml``, ``README.md`` and ``import.json`` (the coordinate map) into a staging folder, loads it with
:func:`~excavator_pin.model.load_model`, checks that it reproduces the file's pose, and only then moves it
into place (nothing half-written).

A cut-open URDF is usually not assembled at zero: it is assembled first by Gauss-Newton on the loop
equations from the role map's ``[reference]`` values (or mid-range), on the branch inside the URDF's
joint ranges. Units: SI (m, rad, kg, Pa, m^3/s, W, N m).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .errors import ExcavatorPinError
from .import_frames import LINK_OF_ROLE, Converted, convert
from .import_mjcf import ImporterError, read_mjcf
from .import_roles import (  # noqa: F401 - the role map's names, importable from here too
    GROUND_Z_MAX,
    LOOP_POINT_MAX,
    MACHINE_TABLES,
    OPTIONAL_TABLES,
    ROLE_KEYS,
    Roles,
    read_roles,
)
from .import_urdf import ACTUATED, read_urdf
from .model import CYLINDER_NAMES, TOPOLOGY, load_model
from .outputs import StagedFolder

__all__ = ["ImportReport", "ImporterError", "JointMap", "Roles", "import_model", "read_roles"]

FILES = ("excavator.urdf", "loops.toml", "machine.toml", "README.md", "import.json")


#: lowest height (m) of the undercarriage's centre of mass above the ground plane (tracks are taller)
UNDERCARRIAGE_COM_MIN = 0.05
#: highest height of the undercarriage's centre of mass above the ground, as a fraction of the boom pivot's
UNDERCARRIAGE_COM_RATIO = 0.5


def _circuit_warnings(roles: Roles) -> list[str]:
    """``[hydraulics] model = "circuit"`` with no ``[circuit]`` table: the circuit is not calibrated."""
    p, h = roles.machine["hydraulics"]
    if h.get("model") == "circuit" and "circuit" not in roles.machine:
        return [
            f'{p}: [hydraulics] model = "circuit" with no [circuit] table: the circuit takes the design-rule '
            "defaults of excavator_pin.circuitspec (engine speeds, pump displacement, spool flows, regeneration), "
            "not calibrated to this machine; give its [circuit] table (docs/import-format.md)"
        ]
    return []


def _ground_check(roles: Roles, model) -> list[str]:
    """Where ``[import] ground_z`` put the ground: under the undercarriage's centre of mass, below the boom
    pivot. Returns the problems found (empty: plausible), each naming the role map and its key."""
    import pinocchio as pin

    pm, pd = model.pin_model, model.pin_data
    pin.forwardKinematics(pm, pd, pin.neutral(pm))
    com_z = float(pm.inertias[0].lever[2])  # the root body (undercarriage) in our root frame, z up from the ground
    boom_z = float(pd.oMi[pm.getJointId(model.joint_name("boom_pivot"))].translation[2])
    where = f"{roles.path}: [import] ground_z = {roles.ground_z:g} m"
    if com_z < UNDERCARRIAGE_COM_MIN:
        return [
            f"{where} puts the ground too high: the undercarriage's centre of mass would be {com_z:.3f} m above "
            f"it (expected more than {UNDERCARRIAGE_COM_MIN:g} m: the tracks stand on the ground); give the height "
            "of the tracks' bottom in your file's world (m)"
        ]
    if com_z > UNDERCARRIAGE_COM_RATIO * boom_z:
        return [
            f"{where} puts the ground too low: the undercarriage's centre of mass would be {com_z:.3f} m above it, "
            f"more than {UNDERCARRIAGE_COM_RATIO:g} x the boom pivot's height ({boom_z:.3f} m; built machines of "
            "3 to 50 t: 0.26 .. 0.29 x); give the height of the tracks' bottom in your file's world (m)"
        ]
    return []


# --------------------------------------------------------------------------
# The report and the files
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class JointMap:
    """One coordinate: ``q_ours = scale * q_user + offset`` (scale +-1; m or rad)."""

    user: str
    scale: float
    offset: float

    def ours(self, x: float) -> float:
        """Our coordinate from the user's."""
        return self.scale * x + self.offset

    def users(self, q: float) -> float:
        """The user's coordinate from ours."""
        return (q - self.offset) / self.scale


@dataclass
class ImportReport:
    """What :func:`import_model` did.

    Attributes:
        name: machine name; source, kind, roles, out: the source file, ``"mjcf"``/``"urdf"``, the role
            map, the model folder written.
        joints: our joint -> :class:`JointMap` (the user's joint, scale, offset).
        world_from_root: (4, 4) our root frame (ground, swing axis) in the user's world.
        qa_file: (4,) our qa at the file's pose; total_mass: kg; lengths: cylinder -> (L_min, L_max) m.
        files: written; notes: conversions and corrections; warnings: what the model leaves out.
    """

    name: str
    source: str
    kind: str
    roles: str
    out: str
    joints: dict[str, JointMap]
    world_from_root: np.ndarray
    qa_file: np.ndarray
    total_mass: float
    lengths: dict[str, tuple[float, float]]
    files: list[str]
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def to_ours(self, values: Mapping[str, float]) -> dict[str, float]:
        """Our joint values from the user's (user joint name -> value); joints not given are left out."""
        return {r: m.ours(values[m.user]) for r, m in self.joints.items() if m.user in values}

    def to_user(self, values: Mapping[str, float]) -> dict[str, float]:
        """The user's joint values (by the user's names) from ours (our joint name -> value)."""
        return {m.user: m.users(values[r]) for r, m in self.joints.items() if r in values}

    def to_dict(self) -> dict:
        """JSON-serialisable (SI units)."""
        d = asdict(self)
        d["world_from_root"] = np.asarray(self.world_from_root).tolist()
        d["qa_file"] = np.asarray(self.qa_file).tolist()
        return d

    def lines(self) -> list[str]:
        """Printable summary."""
        out = [f"imported {self.name} from {self.source} ({self.kind}) into {self.out}:"]
        out.append(f"  total mass {self.total_mass:,.1f} kg; file's pose qa = {np.round(self.qa_file, 6).tolist()}")
        out += [f"  {r:<22} <- {m.user} (x {m.scale:+g}, {m.offset:+.6g})" for r, m in self.joints.items()]
        out += [f"  note: {n}" for n in self.notes] + [f"  warning: {w}" for w in self.warnings]
        return out


def _num(x: float) -> str:
    return repr(float(x))


#: the link and frame names of the written tree (ours): a user's joint name equal to one of them keeps
#: our role name instead (Pinocchio names a joint's frame and a link's frame alike)
_OUR_FRAMES = frozenset(("undercarriage", "bucket_tip", "bucket_tip_fixed", *LINK_OF_ROLE.values()))


def joint_names(roles: Roles) -> tuple[dict[str, str], list[str]]:
    """The joint names of the written model: the user's own (``[joints]`` of the role map), or our role name
    where the user's would clash with one of our link or frame names (or is one of our other roles).

    Returns:
        (role -> written name, notes on the names kept as roles).
    """
    names, notes = {}, []
    for r in TOPOLOGY:
        user = roles.joints[r]
        if user in _OUR_FRAMES or (user in TOPOLOGY and user != r):
            names[r] = r
            notes.append(f"joint {user!r} ({r}) is written as {r!r}: {user!r} names one of our links or roles")
        else:
            names[r] = user
    return names, notes


def _rename_joints(urdf: str, names: dict[str, str]) -> str:
    """``excavator.urdf`` with each role's joint named as in ``names`` (role -> name)."""
    from xml.sax.saxutils import quoteattr

    for role, name in names.items():
        if name != role:
            old = f'<joint name="{role}" type='
            if urdf.count(old) != 1:  # pragma: no cover - the tree is written by import_frames._urdf
                raise ImporterError(f"internal: the written tree has {urdf.count(old)} joints {role!r}")
            urdf = urdf.replace(old, f"<joint name={quoteattr(name)} type=")
    return urdf


def _machine_text(roles: Roles, conv: Converted, names: dict[str, str]) -> str:
    m = {t: v for t, (_, v) in roles.machine.items()}
    out = [
        f"# {roles.name}: GENERATED by excavator-pin import from {roles.path.name}: do not edit by hand.\n",
        "# SI units: m, m^2, m^3, kg, Pa, m^3/s, W, N m, rad, rad/s.\n\n[machine]\n",
        f"name = {json.dumps(roles.name)}\ndescription = {json.dumps(roles.description)}\n",
        'urdf = "excavator.urdf"\nloops = "loops.toml"\n',
        f"operating_mass = {_num(roles.operating_mass or conv.total_mass)}\n",
        f"actuated = {json.dumps([names[r] for r in ACTUATED])}\n",
        'tip_frame = "bucket_tip"\nbucket_link = "bucket"\n\n[hydraulics]\n',
    ]
    out += [f"{k} = {v!r}\n" for k, v in m["hydraulics"].items()]
    for name in CYLINDER_NAMES:
        c = next(c for c in m["cylinder"] if c["name"] == name)
        head = c["count"] * math.pi * c["bore"] ** 2 / 4
        annulus = c["count"] * math.pi * (c["bore"] ** 2 - c["rod"] ** 2) / 4
        L = conv.lengths[name]
        out.append(
            f'\n[[cylinder]]\nname = "{name}"\njoint = {json.dumps(names[name + "_cylinder"])}\n'
            f"count = {int(c['count'])}\n"
            f"bore = {_num(c['bore'])}\nrod = {_num(c['rod'])}\nhead_area = {_num(head)}\nrod_area = {_num(annulus)}\n"
            f"length_min = {_num(L[0])}\nlength_max = {_num(L[1])}\nmax_flow = {_num(c['max_flow'])}\n"
        )
    out.append(f"\n[swing]\njoint = {json.dumps(names['swing'])}\n")
    out += [f"{k} = {_num(v)}\n" for k, v in m["swing"].items() if k != "joint"]
    out.append("\n[bucket]\n")
    for k, v in m["bucket"].items():
        out.append(f"{k} = {json.dumps(v) if isinstance(v, list) else _num(v)}\n")
    if "circuit" in m:
        from .modelfiles import _toml_value

        out.append(
            f"\n# Hydraulic circuit (excavator_pin.circuitspec), from {roles.machine['circuit'][0].name}\n[circuit]\n"
        )
        out += [f"{k} = {_toml_value(v)}\n" for k, v in m["circuit"].items()]
    if any(names[r] != r for r in TOPOLOGY):
        out.append("\n# Your joint names (excavator.urdf keeps them); docs/model-format.md, [roles].\n[roles]\n")
        out += [f"{r} = {json.dumps(names[r])}\n" for r in TOPOLOGY]
    return "".join(out)


def _readme(report: ImportReport) -> str:
    rows = "\n".join(f"| `{r}` | `{m.user}` | {m.scale:+g} | {m.offset:.9g} |" for r, m in report.joints.items())
    notes = "\n".join(f"* {n}" for n in report.notes + [f"warning: {w}" for w in report.warnings]) or "* none"
    return (
        f"# {report.name}\n\nGENERATED by `excavator-pin import` from `{Path(report.source).name}` ({report.kind}) "
        f"with the role map `{Path(report.roles).name}`.\nTotal mass {report.total_mass:,.1f} kg.\n\n"
        "Coordinates: `q_ours = scale * q_user + offset` (rad or m; strokes are `s = L - L_min`):\n\n"
        f"| our joint | your joint | scale | offset |\n| --- | --- | --- | --- |\n{rows}\n\n"
        "Our root frame (ground plane, swing axis, z up, x toward the arm at swing 0) in your world: "
        f"`{np.round(report.world_from_root, 9).tolist()}` (`import.json`).\n\n## Notes\n\n{notes}\n"
    )


def import_model(
    source: str | Path, roles: str | Path | Roles, out: str | Path, *, force: bool = False
) -> ImportReport:
    """Import a user's MJCF or cut-open URDF excavator into our model folder ``out``.

    Args:
        source: the MJCF (``.xml``, ``.mjcf``) or URDF (``.urdf``) file.
        roles: the role map (``roles.toml``) or a :class:`Roles`.
        out: the model folder to write (replaced as a whole).
        force: replace ``out`` if it already holds a model (a folder holding files excavator-pin did not
            write is never replaced), and write a model whose ground plane is implausible (``[import]
            ground_z``: the undercarriage's centre of mass less than 0.05 m above it or more than half the
            boom pivot's height), with a warning.

    Returns:
        The :class:`ImportReport` (the coordinate map, the file's pose, notes and warnings).

    Raises:
        ImporterError: a bad role map or source, a convention the source cannot be converted to, a
            result that does not load or does not reproduce the file's pose, or (without ``force``) an
            implausible ground plane (each naming file and element).
    """
    source, out = Path(source), Path(out)
    roles = roles if isinstance(roles, Roles) else read_roles(roles)
    if not source.is_file():
        raise ImporterError(f"{source}: file not found")
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not force:
        raise ImporterError(f"{out}: exists and is not empty: pass force=True (--force) to replace it")
    head = source.read_bytes()[:4096].decode("utf-8", "replace")
    kind = "urdf" if source.suffix.lower() == ".urdf" or ("<robot" in head and "<mujoco" not in head) else "mjcf"
    tree = read_mjcf(source, roles) if kind == "mjcf" else read_urdf(source, roles)
    cylinders = {c["name"]: c for c in roles.machine["cylinder"][1]}
    relief = roles.machine["hydraulics"][1]["relief_pressure"]
    sw = roles.machine["swing"][1]
    limits = {"swing": (sw["max_torque"], sw["max_speed"])}
    for name, c in cylinders.items():
        limits[f"{name}_cylinder"] = (relief * c["count"] * math.pi * c["bore"] ** 2 / 4, 1.0)
    conv = convert(tree, roles, cylinders, limits)
    names, name_notes = joint_names(roles)
    H = conv.root.homogeneous
    report = ImportReport(
        name=roles.name,
        source=str(source),
        kind=kind,
        roles=str(roles.path),
        out=str(out),
        joints={r: JointMap(*conv.maps[r]) for r in TOPOLOGY},
        world_from_root=H,
        qa_file=conv.qa_file,
        total_mass=conv.total_mass,
        lengths=conv.lengths,
        files=list(FILES),
        notes=tree.notes + conv.notes + name_notes,
        warnings=tree.warnings + conv.warnings + _circuit_warnings(roles),
    )
    meta = report.to_dict() | {"source_sha256": hashlib.sha256(source.read_bytes()).hexdigest()}
    texts = {
        "excavator.urdf": _rename_joints(conv.urdf, names),
        "loops.toml": conv.loops,
        "machine.toml": _machine_text(roles, conv, names),
        "README.md": _readme(report),
        "import.json": json.dumps(meta, indent=2) + "\n",
    }
    with StagedFolder(out, known=FILES, marker=f"excavator-pin import {source.name}") as st:
        for name, text in texts.items():
            (st.path / name).write_text(text)
        try:
            model = load_model(st.path)
        except ExcavatorPinError as exc:
            msg = str(exc)
            staged = f"{st.path / 'machine.toml'}: "
            if "circuit" in roles.machine and msg.startswith(staged + "[circuit]"):
                raise ImporterError(f"{roles.machine['circuit'][0]}: {msg[len(staged) :]}") from None
            if msg.startswith(staged + "[hydraulics] field 'model'"):
                raise ImporterError(f"{roles.machine['hydraulics'][0]}: {msg[len(staged) :]}") from None
            raise ImporterError(
                f"{source}: the imported model does not load: {msg.replace(str(st.path), str(out))}"
            ) from None
        _self_check(source, model, conv)
        ground = _ground_check(roles, model)
        if ground and not force:
            raise ImporterError(f"{ground[0]} (force=True / --force writes the model anyway)")
        if ground:
            report.warnings += ground
            (st.path / "README.md").write_text(_readme(report))
            meta["warnings"] = report.warnings
            (st.path / "import.json").write_text(json.dumps(meta, indent=2) + "\n")
        st.commit()
    return report


def _self_check(source: Path, model, conv: Converted) -> None:
    """The loaded model must give the file's passive angles and tip position at the file's qa."""
    from .closure import close_loops
    from .kinematics import tip_position

    q = close_loops(model, conv.qa_file)
    for r, v in conv.q_file.items():
        got = q[model.joint_index(r)]
        if abs(got - v) > 1e-8:
            raise ImporterError(f"{source}: the imported model closes joint {r!r} at {got:.9g}, the file at {v:.9g}")
    tip = conv.root.act(tip_position(model, q))
    if np.linalg.norm(tip - conv.tip_world) > 1e-8:
        raise ImporterError(
            f"{source}: the imported model puts the tip {np.linalg.norm(tip - conv.tip_world):.3g} m off"
        )
