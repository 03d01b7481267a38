"""The record of a reserve search (:mod:`excavator_pin.reservesearch`): every attempt, the verdict, save/load.

Figures as the simulator reports them (mm, deg, MPa; durations s; CPU s). A search that found no tracked plan has
``chosen`` None and the verdict ``FAILED`` in the record, its summary lines and its JSON.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .errors import ExcavatorPinError
from .outputs import write_json

__all__ = ["RECORD", "Attempt", "ReserveSearch"]

#: the file name of a saved search record
RECORD = "reserve_search.json"


@dataclass
class Attempt:
    """One plan simulated (SI units; tracking figures in mm, deg, MPa as the simulator reports them).

    Attributes:
        index: 0, 1, ... in the order tried.
        kind: ``"cycle"`` (the simulated phases together, the verdict that counts) or ``"phase"`` (one phase
            simulated alone, to find its reserve).
        reserves: phase -> reserve of the plan.
        phases: the phases simulated.
        planned: every phase of the plan (``kind`` cycle) or the simulated phase planned successfully.
        tracked: the simulation's verdict; None when not simulated (the plan failed).
        duration: the plan's cycle duration (s; None when it failed); phase_durations: phase -> tf (s).
        reason: why it failed (the plan's failure or the simulator's reasons), "" when it tracked.
        tracking: the simulation's summary (``SimulationResult.to_dict`` without the wall time), {} = none.
        plan: the plan's result folder name in the work folder; warm_start: the plan it was warm-started
            from after a cold failure (None = cold).
        plan_cpu_s, sim_cpu_s, sim_wall_s: process CPU of planning (on the first attempt that uses the plan) and
            simulating, wall time of simulating (s); 0 when reused.
        reused: read back from an earlier run's work folder.
        earlier_cpu_s: process CPU an earlier, interrupted run spent on what this attempt reused (its plan, on the
            first attempt that uses it, and its simulation; s), as that run recorded it; 0 = nothing reused.
        simulation: the simulation summary's file name in the work folder (None = not simulated).
    """

    index: int
    kind: str
    reserves: dict
    phases: list
    planned: bool
    tracked: bool | None
    duration: float | None
    phase_durations: dict
    reason: str
    tracking: dict
    plan: str
    warm_start: str | None = None
    plan_cpu_s: float = 0.0
    sim_cpu_s: float = 0.0
    sim_wall_s: float = 0.0
    reused: bool = False
    simulation: str | None = None
    earlier_cpu_s: float = 0.0

    def line(self) -> str:
        """One line for progress and summaries."""
        rs = _show(self.reserves, self.phases if self.kind == "phase" else None)
        what = f"{self.kind} {'+'.join(self.phases)}"
        if not self.planned:
            return f"#{self.index} {what} at reserve {rs}: plan FAILED ({_short(self.reason)})"
        t = self.tracking
        mm = "/".join(f"{e['max']:.0f}" if e["max"] is not None else "-" for e in t.get("tracking_mm", {}).values())
        sw = t.get("swing_deg", {}).get("max")
        sw = float("nan") if sw is None else sw  # None: an unfinished run reached no sample
        failed = "UNFINISHED" if t.get("verdict") == "UNFINISHED" else "FAILED-to-track"
        verdict = "tracked" if self.tracked else f"{failed} ({_short(self.reason)})"
        took = f"cycle {self.duration:.3f} s"
        if self.kind == "phase":
            took = f"{'+'.join(self.phases)} {sum(self.phase_durations[p] for p in self.phases):.3f} s ({took})"
        return f"#{self.index} {what} at reserve {rs}: {took}; strokes {mm} mm, swing {sw:.2f} deg: {verdict}" + (
            " [reused]" if self.reused else ""
        )


@dataclass
class ReserveSearch:
    """The record of a search: every attempt, the chosen one, the brackets, the cost.

    Attributes:
        mode: the planning mode (objective included, e.g. "min-time-direct").
        options: the search's settings (JSON-ready).
        attempts: every :class:`Attempt` in order.
        chosen: index of the chosen attempt (a tracked ``cycle`` attempt, the shortest cycle of them), None =
            no tried reserve tracks (the search FAILED).
        brackets: name (a phase, "cycle" or "cap") -> {"tracked": largest tracked reserve or None, "failed":
            smallest failed reserve above it or None}.
        model, script: the model's fingerprint and the script's path.
        plans, simulations: how many plans and simulations this run made (reused ones not counted).
        cpu_s, wall_s: process CPU and wall time of the run (s); loadavg: os.getloadavg() at start and end.
            What earlier runs spent on the reused attempts is :attr:`earlier_cpu_s` (the attempts' sum).
    """

    mode: str
    options: dict
    attempts: list = field(default_factory=list)
    chosen: int | None = None
    brackets: dict = field(default_factory=dict)
    model: str = ""
    script: str = ""
    plans: int = 0
    simulations: int = 0
    cpu_s: float = 0.0
    wall_s: float = 0.0
    loadavg: list = field(default_factory=list)
    version: str = ""

    @property
    def tracked(self) -> bool:
        return self.chosen is not None

    @property
    def verdict(self) -> str:
        return "tracked" if self.tracked else "FAILED"

    @property
    def earlier_cpu_s(self) -> float:
        """CPU (s) that earlier, interrupted runs spent on the attempts this run reused."""
        return float(sum(a.earlier_cpu_s for a in self.attempts))

    @property
    def best(self) -> Attempt | None:
        return self.attempts[self.chosen] if self.chosen is not None else None

    def to_dict(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k != "attempts"}
        best = self.best
        return {
            "verdict": self.verdict,
            "tracked": self.tracked,
            "reserve": best.reserves if best else None,
            "duration_s": best.duration if best else None,
            **d,
            "earlier_cpu_s": self.earlier_cpu_s,
            "attempts": [asdict(a) for a in self.attempts],
        }

    @classmethod
    def from_dict(cls, d: dict, where: str = "record") -> ReserveSearch:
        try:
            attempts = [Attempt(**a) for a in d["attempts"]]
            keys = set(cls.__dataclass_fields__) - {"attempts"}
            rec = cls(attempts=attempts, **{k: d[k] for k in keys if k in d})
        except (KeyError, TypeError) as exc:
            raise ExcavatorPinError(f"{where}: not a reserve search record (missing or bad field {exc})") from None
        if rec.chosen is not None and not (0 <= rec.chosen < len(attempts) and attempts[rec.chosen].tracked):
            raise ExcavatorPinError(f"{where}: field 'chosen' = {rec.chosen!r} is not a tracked attempt")
        return rec

    def save(self, path: str | Path) -> Path:
        """Write the record as strict JSON (a folder gets :data:`RECORD` inside it); returns the file."""
        path = Path(path)
        if path.is_dir():
            path = path / RECORD
        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> ReserveSearch:
        """Read a record written by :meth:`save` (a file or the folder holding :data:`RECORD`)."""
        path = Path(path)
        if path.is_dir():
            path = path / RECORD
        try:
            d = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ExcavatorPinError(f"{path}: not a readable reserve search record: {exc}") from None
        if not isinstance(d, dict):
            raise ExcavatorPinError(f"{path}: not a reserve search record (expected a JSON object)")
        return cls.from_dict(d, str(path))

    def lines(self) -> list[str]:
        """A human-readable summary (the verdict first)."""
        best = self.best
        if best is None:
            head = (
                f"reserve search FAILED: no tried reserve gives a {self.mode} plan that the circuit tracks "
                f"({len(self.attempts)} attempts, down to {self.options.get('r_min')}); there is no chosen plan"
            )
        else:
            head = (
                f"reserve search: tracked at reserve {_show(best.reserves)}: {self.mode} cycle {best.duration:.3f} s "
                f"(attempt #{best.index})"
            )
        out = [head]
        out += ["  " + a.line() for a in self.attempts]
        for name, b in self.brackets.items():
            out.append(f"  bracket {name}: tracked at {b.get('tracked')}, failed at {b.get('failed')}")
        cost = f"  {self.plans} plans, {self.simulations} simulations; CPU {self.cpu_s:.0f} s, wall {self.wall_s:.0f} s"
        reused = [a for a in self.attempts if a.reused or a.earlier_cpu_s > 0]
        if reused:
            cost += (
                f" (this run; {len(reused)} attempts reused from an earlier run, which spent CPU "
                f"{self.earlier_cpu_s:.0f} s on them)"
            )
        out.append(cost)
        return out


def _show(reserves: dict, only=None) -> str:
    vals = {k: v for k, v in reserves.items() if only is None or k in only}
    if len(set(vals.values())) == 1 and (only is not None or len(vals) == len(reserves)):
        return f"{next(iter(vals.values())):g}"
    return ", ".join(f"{k} {v:g}" for k, v in vals.items())


def _short(text: str, n: int = 160) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= n else text[: n - 3] + "..."


def _load_json(path: Path) -> dict | None:
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) else None
