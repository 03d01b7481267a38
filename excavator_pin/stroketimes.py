"""The no-load operational performance test: full-stroke times of each function through the circuit model.

Manufacturers check every new or repaired machine with single-function stroke times (Hyundai's
"operational performance test", Caterpillar's "cylinder speed check", Komatsu's "work equipment speed"),
engine at the work mode's full speed, oil at 50 +- 5 deg C, bucket empty, each function on its own with the
lever fully moved, stopwatch from the start of the motion to the stroke end, the cushioning excluded.

Test postures (Caterpillar, "330D, 336D and 340D Excavators Hydraulic System Cylinder Speed - Check"; the
Hyundai manual publishing the band below gives the times, not the postures):

* **boom raise / lower**: arm and bucket cylinders fully retracted (arm out, bucket open), the bucket on
  the ground (its lowest outline point at ground level) -> boom cylinder fully extended, and back until the
  bucket touches the ground;
* **arm in / out**: boom's A-B line horizontal, bucket cylinder fully extended (curled); arm cylinder fully
  retracted -> fully extended (arm in), and back (arm out);
* **bucket curl / dump**: boom's A-B line horizontal, arm vertical (B-C pointing down); bucket cylinder fully
  retracted -> fully extended (curl), and back (dump);
* **swing**: the bucket-curl posture with the bucket curled; three revolutions from rest.

Method: a one-dimensional time-optimal integration of the single function (not the full planner): the other
actuators hold their posture, the moving coordinate x accelerates at the largest rate the circuit allows
(every row of :func:`~excavator_pin.circuit.circuit_constraints` <= 1, at the rigid-body efforts of the
closed-chain dynamics, which are exactly ``tau0(x) + c(x) v^2 + m(x) a`` for one moving coordinate) until
the steady limit ``v_lim(x)`` (the largest feasible rate at zero acceleration), then follows that limit;
bang-bang, so it is the minimum time of the 1-D problem. The cylinder stops on its cushion (the factory
times exclude the cushion), so there is no deceleration phase: the time is taken over the stroke up to the
start of the far cushion zone (``cushion_length`` of the stroke). The swing's three revolutions are timed
from rest to the end of the third revolution (no stop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .circuit import circuit_constraints
from .circuitspec import circuit_spec
from .dynamics import inverse_dynamics_trajectory
from .errors import ExcavatorPinError
from .kinematics import angles_to_strokes, bucket_pose, strokes_to_angles
from .specs import ExcavatorModel

__all__ = [
    "R300LC9S_BAND",
    "STROKE_TESTS",
    "BandChoice",
    "StrokeTime",
    "factory_band",
    "performance_postures",
    "stroke_times",
]

#: The tests, in order: name -> (actuator index, direction).
STROKE_TESTS = {
    "boom_raise": (1, +1),
    "boom_lower": (1, -1),
    "arm_in": (2, +1),
    "arm_out": (2, -1),
    "bucket_curl": (3, +1),
    "bucket_dump": (3, -1),
    "swing_3rev": (0, +1),
}

#: The published factory band of a 30 t class machine, P mode (the only mode it is published for): test ->
#: (standard s, tolerance s, maximum allowable s). Hyundai, "Operational Performance Test (R300LC-9S)", tables
#: (5) and (8), in "All Model Performance Test Specification", https://www.scribd.com/document/650545872,
#: page 1 (the shipped 30 t machine is calibrated to it: ``models/excavator_30t/README.md``).
R300LC9S_BAND = {
    "boom_raise": (4.0, 0.4, 5.0),
    "boom_lower": (2.5, 0.4, 3.2),
    "arm_in": (3.3, 0.4, 4.3),
    "arm_out": (3.2, 0.3, 4.0),
    "bucket_curl": (2.4, 0.4, 2.9),
    "bucket_dump": (2.4, 0.3, 2.8),
    "swing_3rev": (16.8, 1.5, 21.0),
}


#: The operating-mass class (kg) the R300LC-9S band is shown for.
BAND_CLASS = (25e3, 35e3)


@dataclass(frozen=True)
class BandChoice:
    """Which factory band a model's stroke times are shown against, and whether they are judged by it.

    Attributes:
        band: test -> (standard s, tolerance s, maximum s) (:data:`R300LC9S_BAND`), or None: no band shown.
        judged: the times get an inside / OUTSIDE verdict (the model's circuit is calibrated: its
            machine.toml ``[circuit]`` gives the speeds' figures); False: the band is shown for reference only.
        note: one line saying why the band is not shown or not judged ("" when judged).
    """

    band: dict[str, tuple[float, float, float]] | None
    judged: bool
    note: str


def factory_band(model: ExcavatorModel, mode: str = "power") -> BandChoice:
    """The band of :data:`R300LC9S_BAND` for a model's stroke times, chosen by the model's data, not its name.

    Shown for a machine of the band's class (operating mass in :data:`BAND_CLASS`) in power mode (the only
    mode it is published for); judged (inside / OUTSIDE) only when the model's circuit is calibrated, i.e.
    its ``machine.toml`` ``[circuit]`` gives one of the figures the times follow from (``engine_speed``,
    ``pump_displacement``, ``spool_flow``): a machine on the design-rule default circuit is not the
    R300LC-9S, and its times are not a verdict on it.
    """
    if mode != "power":
        return BandChoice(
            None, False, f"no published band for this mode ({mode}): the R300LC-9S band is P (power) mode's"
        )
    lo, hi = BAND_CLASS
    if not lo <= model.operating_mass <= hi:
        return BandChoice(None, False, "")
    spec = circuit_spec(model)
    speed_keys = [k for k in spec.sources if k in ("engine_speed", "pump_displacement") or k.startswith("spool_flow.")]
    if not any(spec.sources[k].startswith("[machine.toml]") for k in speed_keys):
        return BandChoice(
            R300LC9S_BAND,
            False,
            f"not judged: {model.name} has no [circuit] calibration (its circuit takes the design-rule defaults); "
            "the band is the R300LC-9S's, shown for reference",
        )
    return BandChoice(R300LC9S_BAND, True, "")


@dataclass(frozen=True)
class StrokeTime:
    """One test's result.

    Attributes:
        name: the test (a key of :data:`STROKE_TESTS`).
        time: s.
        start, end: the moving coordinate's range (m or rad).
        posture: (4,) qa at the start.
        peak_rate: largest rate reached (m/s or rad/s).
        limit: the constraint row that limits the steady rate most often along the stroke.
    """

    name: str
    time: float
    start: float
    end: float
    posture: np.ndarray
    peak_rate: float
    limit: str


def _lowest_point(model: ExcavatorModel, qa: np.ndarray) -> float:
    pose = bucket_pose(model, qa)
    o = np.asarray(model.bucket.outline, float) - model.geometry.T
    c, s = math.cos(pose.angle), math.sin(pose.angle)
    return float(pose.z + np.min(s * o[:, 0] + c * o[:, 1]))


def performance_postures(model: ExcavatorModel) -> dict[str, tuple[np.ndarray, float, float]]:
    """Start posture qa (4,) and the moving coordinate's start and end, for each test (see the module doc)."""
    S = np.array([c.stroke for c in model.cylinders])
    cushion = circuit_spec(model).cushion_length
    mid_bucket = strokes_to_angles(model, 0.5 * S)[2]
    # boom: arm out, bucket open, from the bucket on the ground to full extension
    base = np.array([0.0, 0.0, 0.0, 0.0])
    lo, hi = 0.0, S[0]
    if _lowest_point(model, base) < 0:
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            qa = base.copy()
            qa[1] = mid
            lo, hi = (mid, hi) if _lowest_point(model, qa) < 0 else (lo, mid)
    ground = hi
    out: dict[str, tuple[np.ndarray, float, float]] = {}
    end = S[0] * (1 - cushion)
    out["boom_raise"] = (base, ground, end)
    out["boom_lower"] = (base, S[0], max(ground, S[0] * cushion))
    # arm: boom A-B horizontal, bucket curled
    s_boom = angles_to_strokes(model, [0.0, -math.pi / 2, mid_bucket])[0]
    arm = np.array([0.0, s_boom, 0.0, S[2]])
    out["arm_in"] = (arm, 0.0, S[1] * (1 - cushion))
    out["arm_out"] = (arm, S[1], S[1] * cushion)
    # bucket: boom horizontal, arm vertical
    s = angles_to_strokes(model, [0.0, -math.pi / 2, mid_bucket])
    bucket = np.array([0.0, s[0], s[1], 0.0])
    out["bucket_curl"] = (bucket, 0.0, S[2] * (1 - cushion))
    out["bucket_dump"] = (bucket, S[2], S[2] * cushion)
    swing = bucket.copy()
    swing[3] = S[2]
    out["swing_3rev"] = (swing, 0.0, 6 * math.pi)
    return out


def _feasible(model, tau, v, qa, mode, table1) -> tuple[np.ndarray, np.ndarray]:
    out = circuit_constraints(model, tau, v, mode, qa, table1=table1)
    return np.all(out.ratios <= 1.0, axis=1), np.argmax(out.ratios, axis=1)


def _unheld(model, name: str, a: int, x: float, tau, qa, mode: str, table1: bool) -> str:
    """The message for a test posture the hydraulics cannot hold at rest (unit, the limit, what to check)."""
    out = circuit_constraints(model, tau, np.zeros((1, 4)), mode, qa, table1=table1)
    j = int(np.argmax(out.ratios[0]))
    at = f"swing {x:.4f} rad" if a == 0 else f"{model.cylinders[a - 1].name} stroke {x:.4f} m"
    hydraulics = "Table-1 limits" if table1 else "circuit"
    return (
        f"stroke test {name}: the test posture at {at} cannot be held at rest by the {hydraulics} "
        f"({out.names[j]!r} at {out.ratios[0, j]:.2f} x its limit): the machine is too weak for its own front "
        "(check the cylinder bores and counts, the relief pressures and the front's masses in machine.toml)"
    )


def _one(model: ExcavatorModel, name: str, mode: str, n: int, table1: bool) -> StrokeTime:
    a, d = STROKE_TESTS[name]
    qa0, x0, x1 = performance_postures(model)[name]
    spec = circuit_spec(model)
    xs = np.linspace(x0, x1, n + 1)
    Q = np.tile(qa0, (n + 1, 1))
    Q[:, a] = xs if a else 0.0  # the swing angle does not change the dynamics; keep it in range
    e = np.zeros(4)
    e[a] = 1.0
    zero = np.zeros_like(Q)
    three = inverse_dynamics_trajectory(
        model, np.concatenate([Q, Q, Q]), np.concatenate([zero, zero + e, zero]), np.concatenate([zero, zero, zero + e])
    ).tau_a
    tau0, c, m = three[: n + 1], three[n + 1 : 2 * n + 2] - three[: n + 1], three[2 * n + 2 :] - three[: n + 1]
    Qc = Q.copy()
    if a:
        Qc[:, a] = xs
    # steady limit v_lim(x): largest rate (in the test's direction) feasible at zero acceleration
    if a == 0:
        vmax = 1.5 * spec.spool_flow["swing"] / model.swing.volume_per_radian
    else:
        cyl = model.cylinders[a - 1]
        vmax = 1.5 * max(spec.spool_flow.values()) / min(cyl.rod_area, cyl.head_area)
    grid = np.linspace(0.0, vmax, 121)
    lim = np.zeros(n + 1)
    why = []
    for _ in range(2):
        V = np.zeros((n + 1, grid.size, 4))
        V[:, :, a] = d * (lim[:, None] + grid[None, :]) if _ else d * grid[None, :]
        T = tau0[:, None, :] + c[:, None, :] * V[:, :, a : a + 1] ** 2
        ok, arg = _feasible(model, T.reshape(-1, 4), V.reshape(-1, 4), np.repeat(Qc, grid.size, 0), mode, table1)
        ok = ok.reshape(n + 1, grid.size)
        arg = arg.reshape(n + 1, grid.size)
        first_bad = np.where(ok.all(axis=1), grid.size - 1, np.argmin(ok, axis=1))
        if np.any(first_bad == 0) and not _:
            k = int(np.argmax(first_bad == 0))
            raise ExcavatorPinError(_unheld(model, name, a, xs[k], tau0[k : k + 1], Qc[k : k + 1], mode, table1))
        good = np.maximum(first_bad - 1, 0)
        base = lim if _ else np.zeros(n + 1)
        new = base + grid[good]
        if not _:
            why = [int(arg[k, min(first_bad[k], grid.size - 1)]) for k in range(n + 1)]
            lim = new
            grid = np.linspace(0.0, grid[1], 41)
        else:
            lim = new
    names = circuit_constraints(model, tau0[:1], np.zeros((1, 4)), mode, table1=table1).names
    limit = names[max(set(why), key=why.count)]
    # forward integration at the largest feasible acceleration
    v = 0.0
    t = 0.0
    dx = abs(xs[1] - xs[0])
    peak = 0.0
    for k in range(n):
        amax = 2.0 * (lim[k + 1] ** 2 - v**2) / (2 * dx) + 1e-9
        if amax <= 0:
            vn = lim[k + 1]
        else:
            acc = 0.0
            lo, hi = 0.0, amax
            for grid_a in (np.concatenate([[0.0], np.logspace(-6, 0, 48)]), np.linspace(0.0, 1.0, 33)):
                A = lo + (hi - lo) * grid_a
                V = np.zeros((A.size, 4))
                V[:, a] = d * v
                T = tau0[k] + c[k] * v**2 + m[k] * (d * A)[:, None]
                ok, _arg = _feasible(model, T, V, np.tile(Qc[k], (A.size, 1)), mode, table1)
                if not ok.any():
                    break
                j = int(np.flatnonzero(ok).max())
                acc = float(A[j])
                if j == A.size - 1:
                    break
                lo, hi = A[j], A[j + 1]
            vn = min(math.sqrt(v * v + 2 * acc * dx), lim[k + 1])
        if vn + v <= 0:
            raise ExcavatorPinError(f"stroke test {name}: the circuit cannot start the motion at {xs[k]:.4f}")
        t += 2 * dx / (v + vn)
        v = vn
        peak = max(peak, v)
    return StrokeTime(name, t, float(x0), float(x1), qa0, peak, limit)


def stroke_times(
    model: ExcavatorModel, mode: str = "power", *, steps: int = 120, table1: bool = False
) -> dict[str, StrokeTime]:
    """All the tests of :data:`STROKE_TESTS` (see the module docstring).

    Args:
        model: the excavator (its circuit parameters; used whatever ``[hydraulics] model`` says).
        mode: work mode; with ``table1`` only ``"power"`` (Table 1 has one set of limits, no work modes).
        steps: integration steps per stroke.
        table1: through the paper's Table-1 limits instead of the circuit (same postures and strokes).

    Returns:
        Test name -> :class:`StrokeTime`.

    Raises:
        ExcavatorPinError: an unknown mode, or a mode other than power with ``table1``.
    """
    circuit_spec(model).pump_flow_max(mode)
    if table1 and mode != "power":
        raise ExcavatorPinError(
            f"stroke_times: mode {mode!r} with table1: the paper's Table-1 limits have no work modes (the times "
            "would be power mode's); use the circuit for the work modes"
        )
    return {name: _one(model, name, mode, steps, table1) for name in STROKE_TESTS}
