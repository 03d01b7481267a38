"""Checks of a cycle's phases before any is planned: the dig's end pose held with the load.

A phase's own end-pose check (:func:`~excavator_pin.recheck._endpoint_violations`) fails it at once when a pose
breaks a limit for any trajectory. The dig's cannot see its efforts (the soil force depends on the path), but the
dig ends at rest where the lift starts, with the dig's soil in the bucket: :func:`unheld_dig_end` checks that pose
through the lift's client with the least payload a successful dig leaves, so that a machine too weak for its load
fails the dig at once (:func:`failed_at_once`) rather than after a search of durations.

Units: SI (kg, m, rad, s, Pa).
"""

from __future__ import annotations

import time

import numpy as np

from .model import ExcavatorModel
from .planner import PhaseResult
from .recheck import _endpoint_violations, _failed
from .script import MotionScript
from .spline import BoundaryConditions

__all__ = ["failed_at_once", "least_payload", "unheld_dig_end"]


def least_payload(model: ExcavatorModel, script: MotionScript) -> float:
    """The least soil mass (kg) a successful dig leaves in the bucket: its swept volume is at least the dig's
    ``min_volume`` (default the capacity), capped at the capacity, times the soil's density."""
    dig = next((p for p in script.phases if p.name == "dig"), None)
    lim = dig.limits if dig is not None and dig.limits is not None else script.limits
    v_min = getattr(lim, "min_volume", None)
    cap = model.bucket.capacity
    return min(cap if v_min is None else float(v_min), cap) * script.soil.gamma


def unheld_dig_end(model: ExcavatorModel, script: MotionScript) -> str | None:
    """Why the dig's end pose cannot be held with the load, or None.

    The dig's own check of its end poses cannot see its efforts (the soil force depends on the path), but the
    dig ends where the lift starts, at rest, with the dig's soil in the bucket: the lift's client at that pose
    with the least payload a successful dig leaves (:func:`least_payload`) breaks a limit there for any
    trajectory. Only the rows that depend on the efforts count (pressure, torque); a positional limit of the
    lift there (its clearance, the truck) is the lift's own and fails the lift alone. Checked before any phase
    is planned, so that the dig does not search durations in vain.
    """
    from .cycle import phase_client  # the phases' clients (cycle imports this module)

    names = [p.name for p in script.phases]
    if "dig" not in names or names.index("dig") + 1 >= len(names) or names[names.index("dig") + 1] != "lift":
        return None
    lift = script.phases[names.index("lift")]
    client = phase_client(
        model, "lift", script, lift.start, lift.end, payload=least_payload(model, script), limits=lift.limits
    )
    label = getattr(lift, "start_label", "") or "[dig] end (= [lift] start)"
    broken = _endpoint_violations(client, BoundaryConditions(lift.start, lift.start), script.options.margin,
                                  (label, label))  # fmt: skip
    # the efforts' rows only: a positional limit there (clearance, truck) is the lift's own, which it reports
    held = _effort_rows(client, lift.start)
    broken = [m for m in dict.fromkeys(broken) if any(repr(name) in m for name in held)]
    if not broken:
        return None
    kg = least_payload(model, script)
    return (
        f"the machine cannot hold the load at {label}: holding {kg:,.0f} kg of soil at rest there, "
        + "; ".join(broken)
        + " (a weak cylinder or relief for this bucket and soil: check the machine's boom and arm cylinders and "
        "relief, a smaller bucket or a lighter soil)"
    )


def _effort_rows(client, q: np.ndarray) -> set[str]:
    """Names of the client's per-sample rows at rest at ``q`` that depend on the efforts (not positional)."""
    Q = np.vstack([q, q])
    ev = client.evaluate(Q, np.zeros_like(Q), np.zeros_like(Q), True)
    return {
        c.name
        for c in ev.constraints
        if not c.is_global and not (c.d_q is not None and c.d_v is None and c.d_a is None and c.d_tau is None)
    }


def failed_at_once(client, bc, spec, script: MotionScript, mode: str, msg: str) -> PhaseResult:
    """The dig failed without a solve, carrying ``msg`` (the initial guess re-checked, as the planner's
    own end-pose check does)."""
    guess = spec.guess()
    return _failed(client, bc, float(spec.tf), script.options, guess, spec.name, mode, msg, time.perf_counter())
