"""Checks of a model's files that need no geometry: known tables and keys, roles, topology, figures.

Units: SI (m^3/s, W). Each check raises :class:`~excavator_pin.errors.ModelError`
naming the file, the table (``[hydraulics]``, ``[[cylinder]] 2 ('arm')``,
``[[loop]] 1``, ...), the field and what was expected:

* :func:`check_machine_keys` / :func:`check_loop_keys`: every table and key of
  ``machine.toml`` / ``loops.toml`` is one of
  :data:`~excavator_pin.modelformat.MACHINE_KEYS` /
  :data:`~excavator_pin.modelformat.LOOP_KEYS` (a typo would otherwise fall
  back to a default or be ignored);
* :func:`check_hydraulics`: the total flow is at most ``pump_count x
  pump_flow`` and the hydraulic power limit at most the engine power (both to
  a relative 1e-6);
* :func:`read_roles`: ``[roles]`` maps each joint role of
  :data:`~excavator_pin.modelformat.TOPOLOGY` to a distinct URDF name;
* :func:`check_topology`: the URDF tree has the backhoe topology in those
  names (each joint hangs from the joint its role says).

:func:`excavator_pin.model.load_model` runs them while it reads the files.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pinocchio as pin

from .errors import ModelError
from .modelformat import FRAME_ROLES, LOOP_KEYS, MACHINE_KEYS, TOPOLOGY
from .specs import HydraulicsSpec

__all__ = ["check_hydraulics", "check_loop_keys", "check_machine_keys", "check_topology", "read_roles"]


def check_machine_keys(path: Path, machine: dict[str, Any]) -> None:
    """Refuse unknown tables and keys in ``machine.toml``, naming the file, the table and the known keys."""
    unknown = sorted(set(machine) - set(MACHINE_KEYS))
    if unknown:
        hint = ""
        if {"dig", "lift", "dump", "return"} & set(unknown):
            hint = "; this is a motion script: pass it as --script, and the model folder as --model"
        elif {"working_range", "cylinders"} & set(unknown):
            hint = (
                f"; this is a machine sheet: build a model folder from it first "
                f"(excavator-pin build-model {path} --out FOLDER) and pass the folder as --model"
            )
        raise ModelError(f"{path}: unknown tables {unknown} (known: {', '.join(MACHINE_KEYS)}){hint}")
    for name, known in MACHINE_KEYS.items():
        val = machine.get(name)
        if val is None:
            continue
        if name == "cylinder":
            if not isinstance(val, list) or not all(isinstance(t, dict) for t in val):
                raise ModelError(f"{path}: cylinder must be an array of tables [[cylinder]], got {val!r}")
            tables = [
                (f"[[cylinder]] {k + 1}" + (f" ({t['name']!r})" if "name" in t else ""), t) for k, t in enumerate(val)
            ]
        elif not isinstance(val, dict):
            raise ModelError(f"{path}: {name} must be a table [{name}], got {val!r}")
        else:
            tables = [(f"[{name}]", val)]
        for where, table in tables:
            bad = sorted(set(table) - set(known))
            if bad:
                raise ModelError(f"{path}: {where}: unknown keys {bad} (known: {', '.join(known)})")


def check_hydraulics(path: Path, h: HydraulicsSpec) -> None:
    """Figures that contradict each other: more total flow than the pumps give, more power than the engine."""
    pumps = h.pump_count * h.pump_flow
    if h.max_total_flow > pumps * (1 + 1e-6):
        raise ModelError(
            f"{path}: [hydraulics] field 'max_total_flow': {h.max_total_flow:g} m3/s is more than the pumps deliver "
            f"(pump_count {h.pump_count} x pump_flow {h.pump_flow:g} m3/s = {pumps:g} m3/s)"
        )
    if h.engine_power > 0 and h.power_limit > h.engine_power * (1 + 1e-6):
        raise ModelError(
            f"{path}: [hydraulics] field 'power_limit': {h.power_limit:g} W of hydraulic power is more than the "
            f"engine's {h.engine_power:g} W (engine_power)"
        )


def check_loop_keys(path: Path, doc: dict[str, Any]) -> None:
    """Refuse unknown tables and keys in ``loops.toml``."""
    unknown = sorted(set(doc) - set(LOOP_KEYS))
    if unknown:
        raise ModelError(f"{path}: unknown tables {unknown} (known: [closure], [[loop]])")
    if not isinstance(doc.get("closure", {}), dict):
        raise ModelError(f"{path}: closure must be a table [closure]")
    loops = doc.get("loop", [])
    if not isinstance(loops, list) or not all(isinstance(t, dict) for t in loops):
        raise ModelError(f"{path}: loop must be an array of tables [[loop]]")
    tables = [("[closure]", doc.get("closure", {}), LOOP_KEYS["closure"])] + [
        (f"[[loop]] {k + 1}" + (f" ({t['name']!r})" if "name" in t else ""), t, LOOP_KEYS["loop"])
        for k, t in enumerate(loops)
    ]
    for where, table, known in tables:
        bad = sorted(set(table) - set(known))
        if bad:
            raise ModelError(f"{path}: {where}: unknown keys {bad} (known: {', '.join(known)})")


def read_roles(machine_path: Path, machine: dict[str, Any], loops_path: Path) -> dict[str, str]:
    """``[roles]`` of ``machine.toml``: role -> the URDF's name, every joint role of :data:`TOPOLOGY`
    (default: the role's name) and the frame roles given (the others are resolved by the caller)."""
    raw = machine.get("roles", {})
    for key, val in raw.items():
        if not isinstance(val, str) or not val:
            raise ModelError(f"{machine_path}: [roles] field {key!r}: expected a name (a string), got {val!r}")
    roles = {r: raw.get(r, r) for r in TOPOLOGY}
    seen: dict[str, str] = {}
    for r, name in roles.items():
        if name in seen:
            raise ModelError(
                f"{machine_path}: [roles] joint {name!r} is given two roles, {seen[name]!r} and {r!r}"
                + ("" if name in raw.values() else f" ({name!r} is the default name of role {name!r})")
            )
        seen[name] = r
    roles.update({r: raw[r] for r in FRAME_ROLES if r in raw})
    return roles


def check_topology(urdf_path: Path, machine_path: Path, model: pin.Model, roles: dict[str, str]) -> None:
    """The tree must have the backhoe topology :data:`TOPOLOGY` in the names of ``roles``; names what differs."""
    missing = [
        f"{roles[r]!r}" + (f" (role {r})" if roles[r] != r else "")
        for r in TOPOLOGY
        if not model.existJointName(roles[r])
    ]
    if missing:
        raise ModelError(
            f"{urdf_path}: joints {', '.join(missing)} of the excavator topology are missing "
            f"(name your joints for the roles in [roles] of {machine_path.name})"
        )
    role_of = {roles[r]: r for r in TOPOLOGY}

    def describe(name: str | None) -> str:
        if name is None:
            return "the root link"
        role = role_of.get(name)
        if role is None:
            return f"joint {name!r} (no role)"
        return f"joint {name!r}" + (f" (role {role})" if role != name else "")

    for r, parent in TOPOLOGY.items():
        pj = model.parents[model.getJointId(roles[r])]
        got = None if pj == 0 else model.names[pj]
        want = None if parent is None else roles[parent]
        if got != want:
            raise ModelError(
                f"{urdf_path}: not the backhoe topology: {describe(roles[r])} hangs from {describe(got)}, "
                f"expected {describe(want)}"
            )
