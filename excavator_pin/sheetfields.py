"""The machine sheet's fields: tables, keys, SI units, plausible ranges, unit-mistake hints.

A machine sheet (``docs/sheet-format.md``, read by :mod:`excavator_pin.sheet`)
is TOML with the tables :data:`TABLES`, of which :data:`REQUIRED_TABLES` must
be given. Every number of the sheet is described here once, as a :data:`Spec`
``(required, unit, low, high, hint)``: it must be a positive finite number
(whole for :data:`INTEGER_FIELDS`) in SI units (m, kg, m^3, Pa, m^3/s, W,
rad/s, N m, N) within ``[low, high]``; ``hint`` = ``(test, text)`` recognises
the likely unit mistake (a length in mm, a pressure in bar or MPa, a flow in
L/min, a power in kW, a swing speed in rpm, ...) and gives the fix.
:data:`NUMBERS` holds the specs of the flat tables, :data:`CYLINDER_FIELDS`
those of each cylinder. :class:`SheetReader` checks values against them and
raises :class:`SheetError` naming the file, table and key. The names of the
pin points, passive joints and bodies a sheet may override are here as well.

Re-exported by :mod:`excavator_pin.sheet` (``SheetError``, ``PIN_POINTS``,
``BODIES``, ...).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import ExcavatorPinError

__all__ = [
    "BODIES",
    "CYLINDERS",
    "CYLINDER_FIELDS",
    "INTEGER_FIELDS",
    "NUMBERS",
    "PASSIVE_JOINTS",
    "PIN_POINTS",
    "REACH_KEYS",
    "REQUIRED_TABLES",
    "TABLES",
    "SheetError",
    "SheetReader",
    "Spec",
    "mm_hint",
]


class SheetError(ExcavatorPinError):
    """A machine sheet is invalid; the message names the file, table, key and what was expected."""


#: planar pin points accepted in [pins] (B and C are the sheet's boom and arm lengths)
PIN_POINTS = ("A", "D", "K", "E", "P", "Q", "U", "F", "T", "G")
CYLINDERS = ("boom", "arm", "bucket")
PASSIVE_JOINTS = (
    "boom_pivot",
    "arm_pivot",
    "bucket_pivot",
    "boom_cylinder_pivot",
    "arm_cylinder_pivot",
    "bucket_cylinder_pivot",
    "side_link_pivot",
    "h_link_pivot",
)
#: links whose mass properties [masses] may give
BODIES = (
    "undercarriage",
    "upper_structure",
    "boom",
    "arm",
    "bucket",
    "side_link",
    "h_link",
    *(f"{c}_cylinder_{p}" for c in CYLINDERS for p in ("barrel", "rod")),
)


def mm_hint(v: float) -> str:
    return f"looks like mm: give {v / 1000:g} m"


#: the reach figure: the largest tip distance (at any height) or the one with the tip on the ground
#: plane (what most brochures print); a sheet gives exactly one of them
REACH_KEYS = ("max_digging_reach", "max_digging_reach_at_ground")

# key -> (required, unit, low, high, unit-mistake hint: (test, text) or None)
Spec = tuple[bool, str, float, float, Any]
NUMBERS: dict[str, dict[str, Spec]] = {
    "machine": {
        "operating_mass": (
            True,
            "kg",
            500.0,
            300e3,
            (lambda v: v < 500, lambda v: f"looks like t: give {v * 1e3:g} kg"),
        ),
    },
    "working_range": {
        k: (k not in REACH_KEYS, "m", lo, hi, (lambda v: v > 100, mm_hint))
        for k, lo, hi in (
            ("boom_length", 1.0, 15.0),
            ("arm_length", 0.5, 8.0),
            ("max_digging_reach", 2.0, 25.0),
            ("max_digging_reach_at_ground", 2.0, 25.0),
            ("max_digging_depth", 1.0, 20.0),
            ("max_cutting_height", 2.0, 20.0),
            ("max_dumping_height", 1.0, 15.0),
        )
    },
    "bucket": {
        "capacity": (True, "m3", 0.01, 10.0, (lambda v: v > 20, lambda v: f"looks like litres: give {v / 1e3:g} m3")),
        "width": (True, "m", 0.2, 3.0, (lambda v: v > 100, mm_hint)),
        "inner_width": (False, "m", 0.15, 3.0, (lambda v: v > 100, mm_hint)),
        "struck_capacity": (False, "m3", 0.005, 10.0, None),
        "soil_density": (False, "kg/m3", 800.0, 3000.0, (lambda v: v < 10, lambda v: f"looks like t/m3: {v * 1e3:g}")),
    },
    "hydraulics": {
        "pump_count": (True, "", 1, 4, None),
        "pump_flow": (
            True,
            "m3/s",
            5e-5,
            0.02,
            (lambda v: v > 1, lambda v: f"looks like L/min: give {v / 60e3:.4g} m3/s"),
        ),
        "relief_pressure": (
            True,
            "Pa",
            5e6,
            6e7,
            (
                lambda v: v < 1e3,
                lambda v: f"looks like MPa: give {v * 1e6:g} Pa" if v <= 60 else f"looks like bar: give {v * 1e5:g} Pa",
            ),
        ),
        "engine_power": (True, "W", 3e3, 1e6, (lambda v: v < 2e3, lambda v: f"looks like kW: give {v * 1e3:g} W")),
        "power_limit": (False, "W", 2e3, 1e6, (lambda v: v < 2e3, lambda v: f"looks like kW: give {v * 1e3:g} W")),
    },
    "swing": {
        "speed": (
            True,
            "rad/s",
            0.2,
            2.5,
            (lambda v: v > 2.5, lambda v: f"looks like rpm: give {v * 2 * math.pi / 60:.4g} rad/s"),
        ),
        "torque": (True, "N m", 1e3, 1e6, (lambda v: v < 1e3, lambda v: f"looks like kN m: give {v * 1e3:g} N m")),
        "max_flow": (False, "m3/s", 5e-5, 0.05, (lambda v: v > 1, lambda v: f"looks like L/min: {v / 60e3:.4g} m3/s")),
        "relief_pressure": (False, "Pa", 5e6, 6e7, (lambda v: v < 1e3, lambda v: f"looks like MPa/bar: {v:g}")),
        "motor_displacement": (False, "m3/rev", 1e-6, 1e-3, (lambda v: v > 1e-2, lambda v: "looks like cm3: give m3")),
        "reduction": (False, "", 5.0, 500.0, None),
    },
    "forces": {
        k: (False, "N", 1e3, 1e6, (lambda v: v < 1e3, lambda v: f"looks like kN: give {v * 1e3:g} N"))
        for k in ("bucket_digging_force", "arm_crowd_force")
    },
}
CYLINDER_FIELDS: dict[str, Spec] = {
    "bore": (True, "m", 0.03, 0.4, (lambda v: v > 1, mm_hint)),
    "rod": (True, "m", 0.015, 0.3, (lambda v: v > 1, mm_hint)),
    "count": (True, "", 1, 3, None),
    "max_flow": (False, "m3/s", 5e-5, 0.05, (lambda v: v > 1, lambda v: f"looks like L/min: {v / 60e3:.4g} m3/s")),
}
TABLES = (
    "machine",
    "working_range",
    "bucket",
    "cylinders",
    "hydraulics",
    "swing",
    "forces",
    "pins",
    "masses",
    "circuit",
)
REQUIRED_TABLES = ("machine", "working_range", "bucket", "cylinders", "hydraulics", "swing")
INTEGER_FIELDS = {("hydraulics", "pump_count"), ("cylinders", "count")}


class SheetReader:
    """Checks the values of one sheet (``where``: the file or "sheet") against their :data:`Spec`."""

    def __init__(self, where: str):
        self.where = where

    def err(self, table: str, key: str | None, msg: str) -> SheetError:
        at = f"[{table}]" + (f" {key}" if key else "")
        return SheetError(f"{self.where}: {at}: {msg}")

    def number(self, table: str, key: str, v: Any, spec: Spec, name: str | None = None) -> float:
        _, unit, lo, hi, hint = spec
        shown = name or key
        integer = (table, key) in INTEGER_FIELDS
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.err(table, shown, f"expected a {'whole ' if integer else ''}number, got {v!r}")
        if integer and v != int(v):
            raise self.err(table, shown, f"expected a whole number, got {v!r}")
        v = float(v)
        if v <= 0:
            raise self.err(
                table,
                shown,
                f"expected a positive {'whole ' if integer else ''}number{f' ({unit})' if unit else ''}, got {v:g}",
            )
        if hint is not None and hint[0](v):
            raise self.err(table, shown, f"{v:g} {unit} {hint[1](v)}")
        if not lo <= v <= hi:
            raise self.err(table, shown, f"{v:g} {unit} is outside the plausible range {lo:g} .. {hi:g} {unit}")
        return v

    def table(self, raw: dict, name: str) -> dict:
        t = raw.get(name, {})
        if not isinstance(t, dict):
            raise self.err(name, None, f"expected a table [{name}], got {t!r}")
        return t

    def numbers(self, raw: dict, name: str, extra: tuple[str, ...] = ()) -> dict[str, Any]:
        t = self.table(raw, name)
        spec = NUMBERS[name]
        unknown = sorted(set(t) - set(spec) - set(extra))
        if unknown:
            raise self.err(name, None, f"unknown keys {unknown} (known: {', '.join([*spec, *extra])})")
        out: dict[str, Any] = {}
        for key, sp in spec.items():
            if key not in t:
                if sp[0]:
                    raise self.err(name, key, f"missing ({sp[1] or 'number'})")
                continue
            out[key] = self.number(name, key, t[key], sp)
        return out

    def point(self, table: str, key: str, v: Any, n: int, metres: bool = True) -> np.ndarray:
        ok = isinstance(v, list) and len(v) == n
        ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
        if not ok:
            raise self.err(table, key, f"expected {n} finite numbers, got {v!r}")
        arr = np.array(v, dtype=float)
        if metres and np.any(np.abs(arr) > 50):
            raise self.err(table, key, f"{v!r}: coordinates look like mm (give m)")
        return arr
