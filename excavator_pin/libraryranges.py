"""Range checks of a motion library's task parameters: the spec's grid before planning, a query's values.

* :func:`check_grid` (the build, before anything is planned): a ``dig_x`` / ``truck_distance`` beyond the
  machine's reach, a ``dig_depth`` beyond its digging depth (mm given for m: "looks like mm"), and a grid truck
  that would stand on the machine (the script checker's placement test,
  :func:`~excavator_pin.truck.placement_problems`, for every ``truck_distance`` x ``truck_swing``).
* :func:`check_query_units` (a query, before the library's hull is consulted): a value that cannot be meant in
  SI units (a length of metres in the thousands: mm; a swing above 2 pi: degrees) is refused with that hint.
* :func:`outside_fit` (whether a query was extrapolated: outside the hull of the varying parameters, or off a
  parameter the library does not vary, the grade included) and :func:`successful_values` (what the library's
  successful plans span, for messages; its failed plans do not count).

Units: SI (m, rad).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ExcavatorPinError
from .libraryspec import UNITS, LibrarySpecError
from .model import ExcavatorModel
from .script import MotionScript

__all__ = ["check_grid", "check_query_units", "outside_fit", "successful_values"]

#: a length above this (m) is checked against the machine's reach (no excavator reaches this far)
SUSPECT_LENGTH = 30.0


def check_grid(grid: dict, model: ExcavatorModel, script: MotionScript, where: str) -> None:
    """Refuse a grid the machine cannot have meant (see the module docstring).

    Raises:
        LibrarySpecError: naming the spec file, ``[grid]`` and the value.
    """
    _check_lengths(grid, model, where)
    _check_trucks(grid, model, script, where)


def _check_lengths(grid: dict, model: ExcavatorModel, where: str) -> None:
    keys = [k for k in ("dig_x", "truck_distance", "dig_depth") if k in grid]
    if not keys:
        return
    from .kinematics import workspace

    ws = workspace(model, grid=5)
    for k in keys:
        bad = max(grid[k])
        most, what = (ws.depth, "max digging depth") if k == "dig_depth" else (ws.reach, "reach")
        if bad > most:
            hint = f"; {bad:g} looks like mm ({bad / 1000:g} m)" if 10 * most < bad <= 1000 * most else ""
            raise LibrarySpecError(
                f"{where}: [grid] {k} = {bad:g}: expected m, at most the machine's {what} {most:.2f} m "
                f"({model.name}){hint}"
            )


def _check_trucks(grid: dict, model: ExcavatorModel, script: MotionScript, where: str) -> None:
    if not script.truck or not ({"truck_distance", "truck_swing"} & set(grid)):
        return
    from .truck import Truck, machine_footprint, placement_problems

    foot = machine_footprint(model)
    for d in grid.get("truck_distance", [script.truck["distance"]]):
        for sw in grid.get("truck_swing", [script.truck["swing"]]):
            try:
                truck = Truck.from_dict({**script.truck, "distance": d, "swing": sw})
            except ExcavatorPinError as exc:  # (a box over the swing axis is refused by Truck itself)
                raise LibrarySpecError(
                    f"{where}: [grid] truck_distance = {d:g} m, truck_swing = {sw:g} rad: {exc}"
                ) from None
            problems = placement_problems(truck, foot)
            if problems:
                raise LibrarySpecError(
                    f"{where}: [grid] truck_distance = {d:g} m, truck_swing = {sw:g} rad: the truck would stand on "
                    f"the machine: {problems[0]} (a task's [truck], checked before planning)"
                )


def check_query_units(model: ExcavatorModel, params: dict) -> None:
    """Refuse a query value that looks like mm or degrees (``params``: GRID_KEYS -> value or None).

    Cheap for ordinary values: the machine's workspace is computed only for a length above
    :data:`SUSPECT_LENGTH`.

    Raises:
        LibraryError: naming the parameter, the value and the unit it looks like.
    """
    from .libraryindex import LibraryError

    sw = params.get("truck_swing")
    if sw is not None and isinstance(sw, (int, float)) and abs(sw) > 2 * math.pi:
        raise LibraryError(
            f"truck_swing = {sw:g}: expected rad, and {sw:g} looks like degrees ({sw:g} deg = "
            f"{math.radians(sw):.4f} rad)"
        )
    lengths = {k: params.get(k) for k in ("dig_x", "truck_distance", "dig_depth")}
    if not any(isinstance(v, (int, float)) and v > SUSPECT_LENGTH for v in lengths.values()):
        return
    from .kinematics import workspace

    ws = workspace(model, grid=5)
    for k, v in lengths.items():
        most, what = (ws.depth, "max digging depth") if k == "dig_depth" else (ws.reach, "reach")
        if isinstance(v, (int, float)) and v > most:
            hint = f"; {v:g} looks like mm ({v / 1000:g} m)" if 10 * most < v <= 1000 * most else ""
            raise LibraryError(
                f"{k} = {v:g}: expected {UNITS[k]}, at most the machine's {what} {most:.2f} m ({model.name}){hint}"
            )


def outside_fit(task, g, p: np.ndarray) -> bool:
    """Whether ``task`` lies outside what group fit ``g`` was trained on: off a fixed parameter (the grade of
    a library without one included) or outside the hull of the varying ones (``p``: their values)."""
    off = any(abs(getattr(task, k) - v) > 1e-9 * max(1.0, abs(v)) for k, v in g.fixed.items())
    return bool(off or not g.contains(p))


def successful_values(fits: dict, mode: str, key: str, grid: dict) -> str:
    """What the library's successful ``mode`` plans span in ``key``, for a message ("... 6.3 m only");
    ``grid``: the library's grid (its values are said when the library is not fitted yet)."""
    if not fits:
        return f"the library's grid spans {key} {grid[key]} (not fitted yet)"
    lo, hi = math.inf, -math.inf
    for (m, _), g in fits.items():
        if m != mode:
            continue
        if key in g.fixed:
            lo, hi = min(lo, g.fixed[key]), max(hi, g.fixed[key])
        elif key in g.axes:
            i = g.axes.index(key)
            lo, hi = min(lo, float(g.lo[i])), max(hi, float(g.hi[i]))
    unit = UNITS[key]
    if lo > hi:
        return f"the library has no successful {mode} plan"
    if lo == hi:
        return f"the library's successful {mode} plans have {key} = {lo:g} {unit} only"
    return f"the library's successful {mode} plans span {key} {lo:g} .. {hi:g} {unit}"
