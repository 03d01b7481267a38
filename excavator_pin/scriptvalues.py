"""A motion script's values checked against the machine: bucket poses and constraint overrides.

Units: SI (m, rad, Pa, N m, m^3/s, W, rad/s). The script (:mod:`excavator_pin.script`)
gives each phase's ends and vias as bucket poses; :func:`script_pose` turns one
into actuated coordinates ``qa`` (4,) = (swing rad, boom, arm, bucket strokes m):

* ``{x, z, angle, swing}``: the tip at (x, z) in the arm plane (m), the bucket
  angle and the swing (rad), through
  :func:`~excavator_pin.kinematics.inverse_bucket_pose`;
* ``{qa = [...]}``: the coordinates themselves, within the model's ranges.

Angles are checked for degrees (:func:`script_radians`): ``|a| > 2 pi`` is
refused, ``pi < |a| <= 2 pi`` taken modulo 2 pi with a warning. A
``[constraints]`` override of a machine figure (:func:`check_overrides`) must
lie within :data:`OVERRIDE_RANGE` times the machine's own value; outside, the
message names the unit that brings it nearest (bar, MPa, kN m, L/min, kW,
rpm, ...). :class:`ScriptError` is the error of a motion script; all these
names are re-exported by :mod:`excavator_pin.script`.
"""

from __future__ import annotations

import math

import numpy as np

from .constraints import Limits
from .errors import ExcavatorPinError, PoseError
from .kinematics import inverse_bucket_pose
from .model import ExcavatorModel

__all__ = ["OVERRIDES", "OVERRIDE_RANGE", "ScriptError", "check_overrides", "script_pose", "script_radians"]

#: a [constraints] override of a machine figure outside this factor of the machine's own value is refused
OVERRIDE_RANGE = (1e-2, 3.0)
#: the machine figure, unit and the units often given instead, for each overridable limit
OVERRIDES = {
    "relief_pressure": ("Pa", (("bar", 1e5), ("MPa", 1e6), ("kgf/cm2", 98066.5), ("psi", 6894.757))),
    "swing_torque": ("N m", (("kN m", 1e3),)),
    "max_total_flow": ("m3/s", (("L/min", 1e-3 / 60), ("L/s", 1e-3))),
    "power_limit": ("W", (("kW", 1e3), ("hp", 745.7))),
    "swing_speed": ("rad/s", (("rpm", 2 * math.pi / 60), ("deg/s", math.pi / 180))),
}


class ScriptError(ExcavatorPinError):
    """A motion script is invalid; the message names the file, table and field."""


def script_radians(value: float, where: str, name: str, warnings: list[str], what: str) -> float:
    """An angle given in rad, checked for degrees.

    ``|value| > 2 pi`` is refused (it looks like degrees: no angle needs more
    than a full turn). ``pi < |value| <= 2 pi`` is taken modulo 2 pi into
    [-pi, pi] with a warning (``what`` says what that means), except within
    1e-3 rad of pi (a rounded pi), which is clipped silently.
    """
    deg = f"{value:g} deg = {math.radians(value):.4f} rad"
    if abs(value) > 2 * math.pi:
        raise ScriptError(f"{where}: {name} = {value:g} looks like degrees; give radians ({deg})")
    if abs(value) <= math.pi + 1e-3:
        return max(-math.pi, min(math.pi, value))
    wrapped = value - math.copysign(2 * math.pi, value)
    warnings.append(
        f"{where}: {name} = {value:g} rad is outside -pi .. pi; taken as {wrapped:.4f} rad ({what}). "
        f"If you meant degrees: {deg}"
    )
    return wrapped


def script_pose(model: ExcavatorModel, raw, where: str, warnings: list[str] | None = None) -> np.ndarray:
    """qa (4,) of a script pose (a table {x, z, angle, swing} or {qa = [...]}); appends to ``warnings``."""
    warnings = [] if warnings is None else warnings
    if not isinstance(raw, dict):
        raise ScriptError(f"{where}: expected a table {{x, z, angle, swing}} or {{qa = [...]}}, got {raw!r}")
    if "qa" in raw:
        extra = sorted(set(raw) - {"qa"})
        if extra:
            raise ScriptError(f"{where}: give either qa = [...] or x, z, angle, swing, not both (also got {extra})")
        try:
            qa = np.asarray(raw["qa"], dtype=float)
        except (TypeError, ValueError):
            raise ScriptError(f"{where}: qa must be {model.na} numbers, got {raw['qa']!r}") from None
        if qa.shape != (model.na,) or not np.all(np.isfinite(qa)):
            raise ScriptError(f"{where}: qa must be {model.na} finite numbers, got {raw['qa']!r}")
        if abs(qa[0]) > 2 * math.pi:
            raise ScriptError(
                f"{where}: qa[0] (swing) = {qa[0]:g} looks like degrees; give radians "
                f"({qa[0]:g} deg = {math.radians(qa[0]):.4f} rad)"
            )
        lo, hi = model.qa_lower, model.qa_upper
        if np.any(qa < lo) or np.any(qa > hi):
            hint = ""
            if np.any(qa[1:] > 100 * hi[1:]):
                hint = "; the strokes look like mm: give m"
            k = int(np.flatnonzero((qa < lo) | (qa > hi))[0])
            what = "swing (rad)" if k == 0 else f"{model.cylinders[k - 1].name} stroke (m)"
            raise ScriptError(
                f"{where}: qa[{k}], the {what}, = {qa[k]:g} is outside {lo[k]:.6g} .. {hi[k]:.6g} "
                f"(qa {qa.tolist()}){hint}"
            )
        return qa
    unknown = sorted(set(raw) - {"x", "z", "angle", "swing"})
    if unknown:
        raise ScriptError(f"{where}: unknown keys {unknown} (known: x, z, angle, swing, or qa)")
    missing = [k for k in ("x", "z", "angle") if k not in raw]
    if missing:
        raise ScriptError(f"{where}: missing {missing} (or give qa = [...])")
    text = {k: v for k, v in raw.items() if isinstance(v, bool) or not isinstance(v, (int, float))}
    if text:
        raise ScriptError(
            f"{where}: {', '.join(f'{k} = {v!r}' for k, v in text.items())}: expected numbers without quotes "
            "(x, z in m; angle, swing in rad)"
        )
    vals = [float(raw["x"]), float(raw["z"]), float(raw["angle"]), float(raw.get("swing", 0.0))]
    if not all(math.isfinite(v) for v in vals):
        raise ScriptError(f"{where}: x, z, angle, swing must be finite, got {vals}")
    vals[2] = script_radians(vals[2], where, "angle", warnings, "the same bucket orientation")
    vals[3] = script_radians(vals[3], where, "swing", warnings, "the same direction, reached by swinging the other way")
    try:
        return inverse_bucket_pose(model, vals)
    except PoseError as exc:
        hint = "; x and z are in m (they look like mm)" if max(abs(vals[0]), abs(vals[1])) > 100 else ""
        raise ScriptError(f"{where}: unreachable pose: {exc}{hint}") from None


def check_overrides(model: ExcavatorModel, lim: Limits, where: str, warnings: list[str]) -> None:
    """A [constraints] override far from the machine's own figure is a unit mistake; above it, a warning."""
    own = {
        "relief_pressure": model.hydraulics.relief_pressure,
        "swing_torque": model.swing.max_torque,
        "max_total_flow": model.hydraulics.max_total_flow,
        "power_limit": model.hydraulics.power_limit,
        "swing_speed": model.swing.max_speed,
    }
    lo, hi = OVERRIDE_RANGE
    for key, (unit, alternatives) in OVERRIDES.items():
        v = getattr(lim, key)
        if v is None:
            continue
        ref = own[key]
        if not lo * ref <= v <= hi * ref:
            # the unit that brings it nearest to the machine's own figure
            fits = [(abs(math.log(v * f / ref)), name, f) for name, f in alternatives if lo * ref <= v * f <= hi * ref]
            hint = ""
            if fits:
                _, name, f = min(fits)
                hint = f"; it looks like {name} ({v:g} {name} = {v * f:.4g} {unit})"
            raise ScriptError(
                f"{where} {key} = {v:g} {unit} is {v / ref:.3g} x the machine's own {ref:g} {unit} "
                f"({model.name}); SI units: {unit}{hint}"
            )
        if v > ref * (1 + 1e-9):
            msg = (
                f"{where} {key} = {v:g} {unit} is above the machine's own {ref:g} {unit} ({model.name}): "
                "the plan may ask for more than the machine can give"
            )
            if msg not in warnings:
                warnings.append(msg)
    if lim.flow_scale > hi:
        raise ScriptError(f"{where} flow_scale = {lim.flow_scale:g}: expected a factor (1 = as specified), <= {hi:g}")
