"""The machine sheet: a brochure's figures in TOML, read and checked.

The format is documented in ``docs/sheet-format.md``. SI units throughout (m,
kg, m^3, Pa, m^3/s, W, rad/s, N m, N). Required tables: ``[machine]``,
``[working_range]``, ``[bucket]``, ``[cylinders]``, ``[hydraulics]``, ``[swing]``;
optional: ``[forces]`` (brochure breakout/crowd forces, for comparison), ``[pins]``
(designed pin positions and cylinder lengths, overriding the design) and
``[masses]`` (link masses and inertias, overriding the scaling rules) and ``[circuit]`` (the hydraulic
circuit's parameters, copied into machine.toml: :mod:`excavator_pin.circuitspec`). Unknown
tables and keys are refused, and so are values that cannot be meant (a length
in mm, a pressure in bar, a power in kW, a swing speed in rpm, a reach the boom
and arm cannot give, ...), with the likely fix in the message. Each field's
unit, plausible range and unit-mistake hint is :mod:`excavator_pin.sheetfields`
(its names are re-exported here); this module reads the tables into a
:class:`Sheet` and checks the relations between the figures.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .sheetfields import (
    BODIES,
    CYLINDER_FIELDS,
    CYLINDERS,
    PASSIVE_JOINTS,
    PIN_POINTS,
    REACH_KEYS,
    REQUIRED_TABLES,
    TABLES,
    SheetError,
    SheetReader,
    mm_hint,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["BODIES", "PIN_POINTS", "Sheet", "SheetError", "read_sheet"]


@dataclass(frozen=True)
class Sheet:
    """A validated machine sheet (SI units).

    Attributes:
        path: the file read (None for a sheet given as a dict).
        name, description: machine name (a folder-safe identifier) and a free description.
        notes: free text (Markdown) for the model folder's README.
        operating_mass: kg.
        working_range: boom_length, arm_length, max_digging_reach (the largest tip distance from
            the swing axis) or max_digging_reach_at_ground (the largest with the tip on the ground
            plane), max_digging_depth, max_cutting_height, max_dumping_height (m).
        bucket: capacity (m3), width (m) and the optional keys given.
        cylinders: name -> {bore, rod (m), count, optional max_flow (m3/s)}.
        hydraulics: pump_count, pump_flow (m3/s per pump), relief_pressure (Pa),
            engine_power (W), optional power_limit (W).
        swing: speed (rad/s), torque (N m) and the optional keys given.
        forces: optional brochure forces (N): bucket_digging_force, arm_crowd_force.
        pins: the [pins] overrides: points (name -> (2,) m), side_link / h_link (m),
            cylinder lengths (name -> (L_min, L_max) m), passive_limits (joint -> (lo, hi) rad).
        masses: the [masses] overrides: body -> {mass (kg), com (3,) m, inertia (4,) kg m2
            = ixx, iyy, izz, ixz about the CoM}.
        warnings: accepted but unusual input.
    """

    path: Path | None
    name: str
    description: str
    notes: str
    operating_mass: float
    working_range: dict[str, float]
    bucket: dict[str, Any]
    cylinders: dict[str, dict[str, float]]
    hydraulics: dict[str, float]
    swing: dict[str, float]
    forces: dict[str, float] = field(default_factory=dict)
    pins: dict[str, Any] = field(default_factory=dict)
    masses: dict[str, dict[str, Any]] = field(default_factory=dict)
    circuit: dict[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()

    @property
    def reach_at_ground(self) -> bool:
        """True if the sheet's reach is the one at ground level (``max_digging_reach_at_ground``)."""
        return "max_digging_reach_at_ground" in self.working_range

    @property
    def figure_keys(self) -> tuple[str, str, str, str]:
        """The sheet keys of :attr:`targets`, in order (the reach key as the sheet gives it)."""
        return (REACH_KEYS[int(self.reach_at_ground)], "max_digging_depth", "max_cutting_height", "max_dumping_height")

    @property
    def targets(self) -> np.ndarray:
        """(4,) the sheet's reach (at any height, or at ground level), depth, cutting height, dump height (m)."""
        w = self.working_range
        return np.array([w[k] for k in self.figure_keys])


def _pins(r: SheetReader, raw: dict) -> dict[str, Any]:
    t = r.table(raw, "pins")
    lengths = tuple(f"{c}_cylinder" for c in CYLINDERS)
    known = (*PIN_POINTS, "side_link", "h_link", *lengths, "passive_limits")
    unknown = sorted(set(t) - set(known))
    if "B" in unknown or "C" in unknown:
        raise r.err(
            "pins",
            "B" if "B" in unknown else "C",
            "B and C are (boom_length, 0) and (arm_length, 0) by "
            "definition: set [working_range] boom_length / arm_length instead",
        )
    if unknown:
        raise r.err("pins", None, f"unknown keys {unknown} (known: {', '.join(known)})")
    out: dict[str, Any] = {"points": {}, "lengths": {}, "passive_limits": {}}
    for k in PIN_POINTS:
        if k in t:
            out["points"][k] = r.point("pins", k, t[k], 2)
    for k in ("side_link", "h_link"):
        if k in t:
            out[k] = r.number("pins", k, t[k], (True, "m", 0.05, 3.0, (lambda v: v > 100, mm_hint)))
    for k in lengths:
        if k in t:
            L = r.point("pins", k, t[k], 2)
            if not 0.2 <= L[0] < L[1] <= 12.0:
                raise r.err("pins", k, f"expected [L_min, L_max] in m with 0.2 <= L_min < L_max <= 12, got {t[k]!r}")
            out["lengths"][k.removesuffix("_cylinder")] = L
    pl = t.get("passive_limits", {})
    if not isinstance(pl, dict):
        raise r.err("pins", "passive_limits", f"expected a table of joint = [lo, hi] (deg), got {pl!r}")
    bad = sorted(set(pl) - set(PASSIVE_JOINTS))
    if bad:
        raise r.err("pins", "passive_limits", f"unknown joints {bad} (known: {', '.join(PASSIVE_JOINTS)})")
    for k, v in pl.items():
        lim = r.point("pins", f"passive_limits.{k}", v, 2, metres=False) if isinstance(v, list) else None
        if lim is None or not lim[0] < lim[1] or np.any(np.abs(lim) > 360):
            raise r.err("pins", f"passive_limits.{k}", f"expected [lo, hi] in degrees with lo < hi, got {v!r}")
        out["passive_limits"][k] = tuple(float(math.radians(x)) for x in lim)
    return out


def _masses(r: SheetReader, raw: dict) -> dict[str, dict[str, Any]]:
    t = r.table(raw, "masses")
    unknown = sorted(set(t) - set(BODIES))
    if unknown:
        raise r.err("masses", None, f"unknown links {unknown} (known: {', '.join(BODIES)})")
    out = {}
    for body, v in t.items():
        if not isinstance(v, dict) or sorted(v) != ["com", "inertia", "mass"]:
            raise r.err(
                "masses", body, "expected { mass = kg, com = [x, y, z] m, inertia = [ixx, iyy, izz, ixz] kg m2 }"
            )
        m = r.number("masses", f"{body}.mass", v["mass"], (True, "kg", 0.1, 1e5, None))
        com = r.point("masses", f"{body}.com", v["com"], 3)
        inertia = (
            r.point("masses", f"{body}.inertia", v["inertia"], 4, metres=False)
            if isinstance(v["inertia"], list)
            else None
        )
        if inertia is None or np.any(inertia[:3] <= 0):
            raise r.err("masses", f"{body}.inertia", "expected [ixx, iyy, izz, ixz] with positive ixx, iyy, izz")
        out[body] = {"mass": m, "com": com, "inertia": inertia}
    return out


def _circuit(r: SheetReader, raw: dict) -> dict[str, Any]:
    """``[circuit]``: ``model`` ("circuit" or "table1") and the keys of machine.toml's ``[circuit]``, copied
    there as given (their values are checked when the model's circuit is first used,
    :func:`excavator_pin.circuitspec.circuit_spec`)."""
    from .specs import MACHINE_KEYS

    t = r.table(raw, "circuit")
    known = ("model", *MACHINE_KEYS["circuit"])
    unknown = sorted(set(t) - set(known))
    if unknown:
        raise r.err("circuit", None, f"unknown keys {unknown} (known: {', '.join(known)})")
    if t.get("model", "circuit") not in ("circuit", "table1"):
        raise r.err("circuit", "model", f'expected "circuit" or "table1", got {t["model"]!r}')
    return dict(t)


def read_sheet(sheet: str | Path | dict) -> Sheet:
    """Read and check a machine sheet.

    Args:
        sheet: the path of a TOML sheet, or its contents as a dict.

    Returns:
        The validated :class:`Sheet`.

    Raises:
        SheetError: naming the file, the table, the key and what was expected
            (with the likely fix for unit mistakes).
    """
    if isinstance(sheet, dict):
        raw, path, where = sheet, None, "sheet"
    else:
        path = Path(sheet)
        where = str(path)
        if not path.is_file():
            raise SheetError(f"{path}: sheet not found")
        try:
            raw = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise SheetError(f"{path}: invalid TOML: {exc}") from None
    r = SheetReader(where)
    unknown = sorted(set(raw) - set(TABLES))
    if unknown:
        raise SheetError(f"{where}: unknown tables {unknown} (known: {', '.join(TABLES)})")
    for name in REQUIRED_TABLES:
        if name not in raw:
            raise SheetError(f"{where}: missing table [{name}]")
    mt = r.table(raw, "machine")
    mach = r.numbers(raw, "machine", extra=("name", "description", "notes"))
    name = mt.get("name")
    if not isinstance(name, str) or not name or not all(c.isalnum() or c in "_-." for c in name):
        raise r.err("machine", "name", f"expected a name of letters, digits, '_', '-' or '.', got {name!r}")
    description, notes = mt.get("description", ""), mt.get("notes", "")
    for key, val in (("description", description), ("notes", notes)):
        if not isinstance(val, str):
            raise r.err("machine", key, f"expected a string, got {val!r}")
    wr = r.numbers(raw, "working_range")
    given = [k for k in REACH_KEYS if k in wr]
    if len(given) != 1:
        raise r.err(
            "working_range",
            REACH_KEYS[0],
            "give exactly one of max_digging_reach (the largest tip distance from the swing axis, at any "
            "height) and max_digging_reach_at_ground (the largest with the tip on the ground plane, as most "
            f"brochures print it); got {'both' if given else 'neither'}",
        )
    bt = r.table(raw, "bucket")
    bucket: dict[str, Any] = r.numbers(raw, "bucket", extra=("outline", "soil_centroid", "soil_gyration"))
    if "outline" in bt:
        v = bt["outline"]
        if not isinstance(v, list) or len(v) < 3:
            raise r.err("bucket", "outline", f"expected at least 3 [x, z] points (m, bucket frame), got {v!r}")
        bucket["outline"] = np.array([r.point("bucket", f"outline[{k}]", p, 2) for k, p in enumerate(v)])
    for k in ("soil_centroid", "soil_gyration"):
        if k in bt:
            bucket[k] = r.point("bucket", k, bt[k], 3)
    if "soil_gyration" in bucket and np.any(bucket["soil_gyration"] <= 0):
        raise r.err("bucket", "soil_gyration", "expected 3 positive numbers (m2)")
    ct = r.table(raw, "cylinders")
    bad = sorted(set(ct) - set(CYLINDERS))
    if bad:
        raise r.err("cylinders", None, f"unknown cylinders {bad} (known: {', '.join(CYLINDERS)})")
    cylinders = {}
    for c in CYLINDERS:
        v = ct.get(c)
        if not isinstance(v, dict):
            raise r.err("cylinders", c, "missing: expected { bore = m, rod = m, count = n }")
        bad = sorted(set(v) - set(CYLINDER_FIELDS))
        if bad:
            raise r.err("cylinders", c, f"unknown keys {bad} (known: {', '.join(CYLINDER_FIELDS)})")
        cyl = {}
        for k, sp in CYLINDER_FIELDS.items():
            if k not in v:
                if sp[0]:
                    raise r.err("cylinders", f"{c}.{k}", f"missing ({sp[1] or 'number'})")
                continue
            cyl[k] = r.number("cylinders", k, v[k], sp, name=f"{c}.{k}")
        if cyl["rod"] >= cyl["bore"]:
            raise r.err(
                "cylinders", f"{c}.rod", f"rod {cyl['rod']:g} m must be smaller than the bore {cyl['bore']:g} m"
            )
        cylinders[c] = cyl
    sheet_obj = Sheet(
        path=path,
        name=name,
        description=description,
        notes=notes,
        operating_mass=mach["operating_mass"],
        working_range=wr,
        bucket=bucket,
        cylinders=cylinders,
        hydraulics=r.numbers(raw, "hydraulics"),
        swing=r.numbers(raw, "swing"),
        forces=r.numbers(raw, "forces") if "forces" in raw else {},
        pins=_pins(r, raw) if "pins" in raw else {},
        masses=_masses(r, raw) if "masses" in raw else {},
        circuit=_circuit(r, raw) if "circuit" in raw else {},
    )
    warnings = _cross_checks(r, sheet_obj)
    object.__setattr__(sheet_obj, "warnings", tuple(warnings))
    return sheet_obj


def _cross_checks(r: SheetReader, s: Sheet) -> list[str]:
    """Relations between figures that no real machine breaks (errors) or few do (warnings)."""
    w, b = s.working_range, s.bucket
    Lb, La = w["boom_length"], w["arm_length"]
    reach, depth, cut, dump = s.targets
    rkey = s.figure_keys[0]
    # design-rule bucket tip radius (the 30 t machine's 1.58 m at 1.275 m3 / 1.30 m)
    R = 1.58 * math.sqrt((b["capacity"] / b["width"]) / (1.275 / 1.30))
    if reach < 0.9 * (Lb + La):
        raise r.err(
            "working_range",
            rkey,
            f"{reach:g} m is shorter than the boom and arm nearly straight give (0.9 x ({Lb:g} + {La:g}) = "
            f"{0.9 * (Lb + La):.2f} m): the reach runs from the swing axis to the tooth tip; check boom_length "
            "and arm_length (or a reach in another unit)",
        )
    if reach > 1.6 * (Lb + La) + R:
        raise r.err(
            "working_range",
            rkey,
            f"{reach:g} m is more than boom + arm + bucket can give ({1.6 * (Lb + La) + R:.2f} m at most); "
            "check boom_length and arm_length",
        )
    if depth >= reach:
        raise r.err("working_range", "max_digging_depth", f"{depth:g} m is not below the reach {reach:g} m (swapped?)")
    if depth > Lb + La + R:
        raise r.err(
            "working_range",
            "max_digging_depth",
            f"{depth:g} m is deeper than boom + arm + bucket hanging straight down ({Lb + La + R:.2f} m)",
        )
    if dump >= cut:
        raise r.err(
            "working_range",
            "max_dumping_height",
            f"{dump:g} m is not below the cutting height {cut:g} m: the dump height is taken with the bucket "
            "hanging tip-down below its pin, so it is always lower (swapped?)",
        )
    per_t = b["capacity"] / (s.operating_mass / 1e3)
    if not 0.01 <= per_t <= 0.15:
        raise r.err(
            "bucket",
            "capacity",
            f"{b['capacity']:g} m3 for a {s.operating_mass / 1e3:g} t machine is {per_t:.3f} m3/t; excavator "
            "buckets hold 0.02 .. 0.08 m3 per t of operating mass (check the capacity and [machine] operating_mass)",
        )
    warnings = []
    size = (s.operating_mass / 29300.0) ** (1 / 3)
    if not 1500 <= s.operating_mass <= 80e3:
        warnings.append(
            f"{r.where}: [machine] operating_mass {s.operating_mass:g} kg is outside 1.5 .. 80 t, the range the "
            "design rules were checked on"
        )
    if not 0.6 <= Lb / (6.25 * size) <= 1.6:
        warnings.append(
            f"{r.where}: [working_range] boom_length {Lb:g} m is unusual for a {s.operating_mass / 1e3:g} t machine "
            f"(about {6.25 * size:.2f} m scaled from the 30 t machine)"
        )
    if La > Lb:
        warnings.append(f"{r.where}: [working_range] arm_length {La:g} m is longer than the boom {Lb:g} m")
    if not 0.02 <= per_t <= 0.08:
        warnings.append(f"{r.where}: [bucket] capacity {b['capacity']:g} m3 is {per_t:.3f} m3 per t (usual 0.02-0.08)")
    if "inner_width" in b and b["inner_width"] >= b["width"]:
        raise r.err("bucket", "inner_width", f"{b['inner_width']:g} m must be below the width {b['width']:g} m")
    return warnings
