"""The role map of ``import`` (``roles.toml``, ``docs/import-format.md``): read and checked.

The role map says which of the user's joints plays which of our 12 roles (``[joints]``:
:data:`~excavator_pin.modelformat.TOPOLOGY` -> the user's joint names), where the tip is
(``[tip]``: an MJCF site, a URDF frame, or a body and a point), the loop cuts of a cut-open URDF
(``[[loop]]``: a point in each of two link frames, m, at most ``LOOP_POINT_MAX`` = 30 m from the
link's origin; a point that would be right in mm is named as such), the joints frozen at their file
value (``[import] lock``), a pose near an assembled one (``[reference]``: m or rad), the height of the
ground plane in the user's world (``[import] ground_z``, m, within +-``GROUND_Z_MAX`` = 50 m), and
the machine data a robot file does not carry (``[hydraulics]``, ``[swing]``, ``[[cylinder]]``,
``[bucket]``, optional ``[circuit]``; in the role map or its ``[import] machine`` fragment; SI units:
Pa, m^3/s, W, N m, rad/s, m, m^3, kg/m^3), each number checked for plausibility as ``machine.toml``'s
are (:mod:`excavator_pin.model`).

Every refusal is an :class:`~excavator_pin.import_mjcf.ImporterError` naming the file (the role map
or its fragment), the table, the key and what was expected. Used by
:func:`excavator_pin.importers.import_model`.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ModelError
from .import_mjcf import ImporterError
from .model import CYLINDER_NAMES, MACHINE_KEYS, TOPOLOGY, _Fields

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["GROUND_Z_MAX", "LOOP_POINT_MAX", "MACHINE_TABLES", "OPTIONAL_TABLES", "ROLE_KEYS", "Roles", "read_roles"]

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
