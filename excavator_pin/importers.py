"""``import``: our model folder from a user's MJCF (loops as ``<connect>``) or cut-open URDF and a role map.

:func:`import_model` reads the role map (``roles.toml``, ``docs/import-format.md``: which of the user's
joints plays which of our 12 roles, the tip, the loop cuts, the machine data a robot file does not carry),
reads the source (:mod:`excavator_pin.import_mjcf` for MJCF, Pinocchio's URDF parser plus the role map's
loop pairs for URDF), converts it to our conventions and link names (:mod:`excavator_pin.import_frames`),
keeping the user's joint names (``excavator.urdf``; ``[roles]`` in ``machine.toml`` names each joint's role),
writes ``excavator.urdf``, ``loops.toml``, ``machine.toml``, ``README.md`` and ``import.json`` (the
coordinate map) into a staging folder, loads it with :func:`~excavator_pin.model.load_model`, checks that
it reproduces the file's pose, and only then moves it into place (nothing half-written).

A cut-open URDF is usually not assembled at zero: it is assembled first by Gauss-Newton on the loop
equations from the role map's ``[reference]`` values (or mid-range), on the branch inside the URDF's
joint ranges. Units: SI (m, rad, kg, Pa, m^3/s, W, N m).
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ExcavatorPinError, ModelError
from .import_frames import LINK_OF_ROLE, Converted, convert
from .import_mjcf import ImporterError, read_mjcf
from .import_urdf import ACTUATED, read_urdf
from .model import CYLINDER_NAMES, MACHINE_KEYS, TOPOLOGY, _Fields, load_model
from .outputs import StagedFolder

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["ImportReport", "ImporterError", "JointMap", "Roles", "import_model", "read_roles"]

#: the tables of ``roles.toml`` and their keys (``joints``: our roles; ``reference``: any joint name)
ROLE_KEYS: dict[str, tuple[str, ...] | None] = {
    "import": ("name", "description", "machine", "ground_z", "tolerance", "operating_mass", "lock"),
    "joints": tuple(TOPOLOGY),
    "tip": ("site", "frame", "body", "point"),
    "loop": ("name", "equality", "link_a", "point_a", "link_b", "point_b"),
    "reference": None,
    "hydraulics": MACHINE_KEYS["hydraulics"],
    "swing": MACHINE_KEYS["swing"],
    "cylinder": MACHINE_KEYS["cylinder"],
    "bucket": MACHINE_KEYS["bucket"],
    "circuit": MACHINE_KEYS["circuit"],
}
#: the machine tables of the role map (or its ``machine`` fragment): required, then optional ones
MACHINE_TABLES = ("hydraulics", "swing", "cylinder", "bucket")
OPTIONAL_TABLES = ("circuit",)
FILES = ("excavator.urdf", "loops.toml", "machine.toml", "README.md", "import.json")


@dataclass
class Roles:
    """A read and checked role map (see ``docs/import-format.md``).

    Attributes:
        path: the file; name, description: of the machine; joints: our role -> the user's joint name.
        tip: the [tip] table; loops: the [[loop]] tables; lock: user joints frozen at their file value.
        ground_z: height of the ground plane in the user's world (m); tolerance: of the convention checks (m, rad).
        reference: user joint -> value near an assembled pose (URDF); operating_mass: kg or None (= total).
        machine: the machine tables (hydraulics, swing, cylinder, bucket; circuit if given), each as
            (the file holding it, the table), from the role map or its fragment.
    """

    path: Path
    name: str
    description: str
    joints: dict[str, str]
    tip: dict[str, Any]
    loops: list[dict[str, Any]]
    lock: tuple[str, ...]
    ground_z: float
    tolerance: float
    reference: dict[str, float]
    operating_mass: float | None
    machine: dict[str, Any]


def _toml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ImporterError(f"{path}: file not found")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ImporterError(f"{path}: invalid TOML: {exc}") from None


def _check_keys(path: Path, doc: dict[str, Any], allowed: tuple[str, ...]) -> None:
    unknown = sorted(set(doc) - set(allowed))
    if unknown:
        raise ImporterError(f"{path}: unknown tables {unknown} (known: {', '.join(allowed)})")
    for table in allowed:
        val = doc.get(table)
        if val is None or ROLE_KEYS[table] is None:
            continue
        many = table in ("loop", "cylinder")
        if many != isinstance(val, list) or not all(isinstance(t, dict) for t in (val if many else [val])):
            raise ImporterError(f"{path}: {table} must be {'an array of tables [[' if many else 'a table ['}{table}]")
        for k, t in enumerate(val if many else [val]):
            bad = sorted(set(t) - set(ROLE_KEYS[table]))
            if bad:
                where = f"[[{table}]] {k + 1}" if many else f"[{table}]"
                raise ImporterError(f"{path}: {where}: unknown keys {bad} (known: {', '.join(ROLE_KEYS[table])})")


def read_roles(path: str | Path) -> Roles:
    """Read and check a role map.

    Raises:
        ImporterError: unknown tables or keys, a missing role, a wrong type or an implausible machine figure,
            naming the file, the table, the key and what was expected.
    """
    try:
        return _read_roles(Path(path))
    except ImporterError:
        raise
    except ModelError as exc:  # the machine.toml checks of model.py: same messages, our error class
        raise ImporterError(str(exc)) from None


def _read_roles(path: Path) -> Roles:
    doc = _toml(path)
    _check_keys(path, doc, tuple(ROLE_KEYS))
    imp = _Fields(path, doc.get("import", {}), "import")
    jt = doc.get("joints")
    if jt is None:
        raise ImporterError(f"{path}: missing table [joints] (our roles {', '.join(TOPOLOGY)} -> your joint names)")
    missing = [r for r in TOPOLOGY if r not in jt]
    if missing:
        raise ImporterError(f"{path}: [joints]: missing roles {missing}: expected your joint name for each")
    for r, v in jt.items():
        if not isinstance(v, str) or not v:
            raise ImporterError(f"{path}: [joints] key {r!r}: expected a joint name (string), got {v!r}")
    dup = sorted({v for v in jt.values() if list(jt.values()).count(v) > 1})
    if dup:
        raise ImporterError(f"{path}: [joints]: joints {dup} are given more than one role")
    tip = doc.get("tip", {})
    if not any(k in tip for k in ("site", "frame", "body")):
        raise ImporterError(f"{path}: [tip]: expected 'site' (MJCF), 'frame' (URDF) or 'body' with 'point'")
    loops = doc.get("loop", [])
    for k, lp in enumerate(loops):
        lf = _Fields(path, lp, f"[loop] {k + 1}")
        if "equality" not in lp:
            for side in ("a", "b"):
                lf.string(f"link_{side}")
                lp[f"point_{side}"] = pt = lf.vector(f"point_{side}", 3)
                if np.abs(pt).max() > LOOP_POINT_MAX:
                    hint = (
                        f"; it looks like mm (give {np.round(pt / 1e3, 6).tolist()} m)"
                        if np.abs(pt).max() <= 1e3 * LOOP_POINT_MAX
                        else ""
                    )
                    raise ImporterError(
                        f"{path}: [[loop]] {k + 1} point_{side}: {pt.tolist()} m is farther than {LOOP_POINT_MAX:g} m "
                        f"from the origin of link {lp[f'link_{side}']!r} (expected a point in the link's frame, "
                        f"in m){hint}"
                    )
    lock = imp.get("lock", [])
    if not isinstance(lock, list) or not all(isinstance(x, str) for x in lock):
        raise ImporterError(f"{path}: [import] key 'lock': expected a list of joint names, got {lock!r}")
    ref = doc.get("reference", {})
    for k, v in ref.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ImporterError(f"{path}: [reference] key {k!r}: expected a number (m or rad), got {v!r}")
    machine = {t: doc[t] for t in (*MACHINE_TABLES, *OPTIONAL_TABLES) if t in doc}
    if "machine" in imp.table:
        frag_path = (path.parent / imp.string("machine")).resolve()
        frag = _toml(frag_path)
        _check_keys(frag_path, frag, (*MACHINE_TABLES, *OPTIONAL_TABLES))
        both = sorted(set(frag) & set(machine))
        if both:
            raise ImporterError(f"{path}: tables {both} are given both here and in {frag_path}: give them once")
        machine.update({t: (frag_path, frag[t]) for t in frag})
    machine = {t: v if isinstance(v, tuple) else (path, v) for t, v in machine.items()}
    _check_machine(path, machine)
    om = imp.get("operating_mass", None)
    return Roles(
        path=path,
        name=imp.string("name", path.parent.name or "imported"),
        description=imp.string("description", ""),
        joints={r: jt[r] for r in TOPOLOGY},
        tip=tip,
        loops=loops,
        lock=tuple(lock),
        ground_z=_ground_z(path, imp),
        tolerance=imp.number("tolerance", 1e-6),
        reference={k: float(v) for k, v in ref.items()},
        operating_mass=None if om is None else imp.number("operating_mass"),
        machine=machine,
    )


#: largest coordinate (m) of a [[loop]] point in its link's frame (the longest boom is shorter)
LOOP_POINT_MAX = 30.0
#: largest |ground_z| (m) of the role map: the ground plane's height in the user's world, near the machine
GROUND_Z_MAX = 50.0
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


def _ground_z(path: Path, imp: _Fields) -> float:
    """``[import] ground_z`` (m): finite and within +-GROUND_Z_MAX m, with the unit a slip looks like."""
    v = imp.number("ground_z", 0.0, positive=False)
    if abs(v) > GROUND_Z_MAX:
        hint = f"; it looks like mm ({v:g} mm = {v / 1e3:g} m)" if abs(v) / 1e3 <= GROUND_Z_MAX else ""
        raise ImporterError(
            f"{path}: [import] field 'ground_z': {v:g} m is not the height of a ground plane near the machine "
            f"(expected the height of the tracks' bottom in your file's world, in m, within +-{GROUND_Z_MAX:g} m)"
            f"{hint}"
        )
    return v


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


def _check_machine(path: Path, machine: dict[str, tuple[Path, Any]]) -> None:
    """The machine data: every table present, numbers plausible (the messages name the file holding it)."""
    for t in MACHINE_TABLES:
        if t not in machine:
            raise ImporterError(f"{path}: missing table [{t}] (or [[{t}]]): machine data the source does not carry")
    p, h = machine["hydraulics"]
    hf = _Fields(p, h, "hydraulics")
    for k in ("relief_pressure", "pump_flow", "max_total_flow", "power_limit"):
        hf.plausible("hydraulics", k)
    hf.number("pump_count")
    p, s = machine["swing"]
    sf = _Fields(p, s, "swing")
    for k in MACHINE_KEYS["swing"][1:]:
        sf.plausible("swing", k)
    p, cyl = machine["cylinder"]
    if sorted(c.get("name", "") for c in cyl) != sorted(CYLINDER_NAMES):
        raise ImporterError(f"{p}: [[cylinder]]: expected one table each named {list(CYLINDER_NAMES)}")
    for c in cyl:
        cf = _Fields(p, c, f"cylinder {c['name']!r}")
        cf.number("count")
        for k in ("bore", "rod", "max_flow", *(k for k in ("length_min", "length_max") if k in c)):
            cf.plausible("cylinder", k)
        if c["rod"] >= c["bore"]:
            raise cf._err("rod", f"rod diameter {c['rod']} m must be smaller than the bore {c['bore']} m")
    p, b = machine["bucket"]
    bf = _Fields(p, b, "bucket")
    for k in ("width", "inner_width", "capacity", "struck_capacity", "soil_density"):
        bf.plausible("bucket", k)
    for k in ("soil_centroid", "soil_gyration"):
        bf.vector(k, 3)
    out = np.asarray(b.get("outline"), dtype=float) if isinstance(b.get("outline"), list) else np.zeros(0)
    if out.ndim != 2 or out.shape[1] != 2 or len(out) < 3:
        raise bf._err("outline", "expected a list of at least 3 [x, z] points (m, bucket pin-tip frame)")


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
