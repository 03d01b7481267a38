"""What ``build-model`` reports: the :class:`BuildReport` and the model README's tables of every number.

:class:`BuildReport` holds the sheet's working-range figures and the loaded model's (m; ``reach``,
``depth``, ``cutting_height``, ``dump_height``), their errors ``100 (achieved / asked - 1)`` (%), the
operating mass and the model's total mass (kg), the fitted and design-rule parameters (m or rad), the
files written, the warnings and the design checks. A build is :attr:`BuildReport.ok` when every figure
is within ``TOLERANCE`` (1 %, :mod:`excavator_pin.frontdesign`) and the mass within ``MASS_TOLERANCE``
(0.5 %).

:func:`readme_sections` gives the tables of the model folder's ``README.md``
(:func:`excavator_pin.drafts.readme_text`): each pin point (m, in its body's frame), cylinder (bore
and rod in mm, lengths in m, angle window in deg), passive joint range (deg), body (mass kg, CoM m,
inertia kg m^2 about the CoM) and ``machine.toml`` value (SI units), with its source: the sheet, a
design rule, or a rule plus the least-squares fit to the working range.

Used by :func:`excavator_pin.builder.build_model`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from .design import DesignChecks
from .frontdesign import FIGURES, TOLERANCE
from .modelfiles import ModelPlan, fmt
from .sheet import Sheet

__all__ = ["MASS_TOLERANCE", "BuildReport", "readme_sections"]

#: the largest relative error of the model's total mass against the sheet's operating mass (0.5 %)
MASS_TOLERANCE = 0.005


@dataclass
class BuildReport:
    """What :func:`~excavator_pin.builder.build_model` did.

    Attributes:
        name: machine name; sheet: the sheet file (or None); out: the model folder written.
        asked, achieved: figure -> m (``reach``, ``depth``, ``cutting_height``, ``dump_height``): the sheet's
            and the loaded model's (:func:`~excavator_pin.kinematics.workspace`).
        errors_pct: figure -> (achieved / asked - 1) x 100.
        mass_asked, mass_achieved: operating mass and the model's total mass (kg); mass_error_pct.
        fitted: fit parameter -> value (m or rad); rule: their design-rule values.
        files: the files written; cycle: what happened to ``cycle.toml``.
        warnings: unmet figures, impossible cylinders, failed design checks, unusual sheet values.
        forced: True if written despite misses; build_time_s: wall time of the whole build (s).
        design: the :class:`~excavator_pin.design.DesignChecks` of the model.
        forces: for each force the sheet's ``[forces]`` gives: name -> (sheet, model) in N (information:
            brochures use their own pressure, e.g. a power boost, and bucket position).
        reach_at_ground: True if the sheet gives ``max_digging_reach_at_ground``: ``reach`` in asked /
            achieved is then the reach with the tip on the ground plane
            (:func:`~excavator_pin.builder.reach_at_ground`).
        script: the motion script in ``out`` to plan with: ``cycle.toml``, or ``cycle.draft.toml`` when the
            kept ``cycle.toml`` does not load with the new model; "" when the new draft does not load.
    """

    name: str
    sheet: str | None
    out: str
    asked: dict[str, float]
    achieved: dict[str, float]
    errors_pct: dict[str, float]
    mass_asked: float
    mass_achieved: float
    mass_error_pct: float
    fitted: dict[str, float]
    rule: dict[str, float]
    files: list[str]
    cycle: str
    warnings: list[str] = field(default_factory=list)
    forced: bool = False
    build_time_s: float = 0.0
    design: DesignChecks | None = None
    forces: dict[str, tuple[float, float]] = field(default_factory=dict)
    reach_at_ground: bool = False
    script: str = "cycle.toml"

    @property
    def ok(self) -> bool:
        """Every figure within 1 % and the mass within 0.5 %."""
        return all(abs(e) <= 100 * TOLERANCE for e in self.errors_pct.values()) and (
            abs(self.mass_error_pct) <= 100 * MASS_TOLERANCE
        )

    def to_dict(self) -> dict:
        """JSON-serialisable dict (SI units; percentages as named)."""
        d = asdict(self)
        d["design"] = self.design.to_dict() if self.design is not None else None
        d["ok"] = self.ok
        return d

    def lines(self) -> list[str]:
        """Printable summary: figures, mass, time, warnings, then the design checks."""
        out = [f"built {self.name} in {self.out} ({self.build_time_s:.1f} s){' [forced]' if self.forced else ''}:"]
        for k in FIGURES:
            label = "reach (ground)" if k == "reach" and self.reach_at_ground else k
            out.append(
                f"  {label:<15} sheet {self.asked[k]:7.3f} m  model {self.achieved[k]:7.3f} m  "
                f"({self.errors_pct[k]:+.2f} %)"
            )
        out.append(
            f"  total mass      sheet {self.mass_asked:,.0f} kg  model {self.mass_achieved:,.0f} kg  "
            f"({self.mass_error_pct:+.3f} %)"
        )
        for k, (asked, got) in self.forces.items():
            out.append(
                f"  {k.replace('_', ' ')}: sheet {asked / 1e3:,.1f} kN, model at relief {got / 1e3:,.1f} kN "
                f"({100 * (got / asked - 1):+.1f} %)"
            )
        out.append(f"  files: {', '.join(self.files)}; cycle.toml: {self.cycle}")
        out += [f"  warning: {w}" for w in self.warnings]
        if self.design is not None:
            out += self.design.lines()
        return out


def _deg(x: float) -> str:
    return f"{math.degrees(x):.2f} deg"


def readme_sections(sheet: Sheet, design, passive, psrc, bodies, bsrc, plan: ModelPlan) -> dict[str, list[tuple]]:
    """README tables: every number and its source."""
    lk = design.linkage
    pins = sheet.pins.get("points", {}) if sheet.pins else {}
    lengths = sheet.pins.get("lengths", {}) if sheet.pins else {}
    fit_of = {
        "A": ("xA", "zA"),
        "T": ("R",),
        "D": ("theta_lo", "theta_hi"),
        "Q": ("arm_centre",),
        "G": ("bucket_centre",),
    }
    frames = {
        "A": "upper",
        "D": "upper",
        "B": "boom",
        "K": "boom",
        "E": "boom",
        "P": "boom",
        "C": "arm",
        "Q": "arm",
        "U": "arm",
        "F": "arm",
        "T": "bucket",
        "G": "bucket",
    }
    rows = []
    for k, frame in frames.items():
        p = getattr(lk, k)
        if k in pins:
            src = "sheet [pins]"
        elif k in ("B", "C"):
            src = "sheet (boom_length / arm_length)"
        elif any(design.sources.get(f) == "fit" for f in fit_of.get(k, ())):
            src = "rule + fit (" + ", ".join(fit_of[k]) + ")"
        else:
            src = "rule"
        rows.append((f"{k} ({frame} frame)", f"({fmt(p[0])}, {fmt(p[1])}) m", src))
    for k in ("side_link", "h_link"):
        rows.append((k, f"{fmt(getattr(lk, k))} m", "sheet [pins]" if sheet.pins and k in sheet.pins else "rule"))
    win = lk.angle_ranges()
    cyl_rows = []
    for i, c in enumerate(plan.cylinders):
        src = "sheet [pins]" if c.name in lengths else "rule + fit (angle window)"
        L0, L1 = c.lengths
        cyl_rows.append((f"{c.name}: {c.count} x {1e3 * c.bore:.0f}/{1e3 * c.rod:.0f} mm", "count, bore, rod", "sheet"))
        cyl_rows.append(
            (
                f"{c.name}: L_min .. L_max",
                f"{fmt(L0)} .. {fmt(L1)} m (ratio {L1 / L0:.3f}; angle {_deg(win[i, 0])} .. {_deg(win[i, 1])})",
                src,
            )
        )
    lim_rows = [(k, f"{_deg(lo)} .. {_deg(hi)}", psrc[k]) for k, (lo, hi) in passive.items()]
    mass_rows = [
        (
            k,
            f"{b.mass:,.2f} kg, CoM ({', '.join(fmt(c) for c in b.com)}) m, "
            f"I ({', '.join(f'{x:.6g}' for x in b.inertia)})",
            bsrc[k],
        )
        for k, b in bodies.items()
    ]
    mach_rows = [(k, v if isinstance(v, str) else f"{v}", plan.notes.get(k, "")) for k, v in _machine_rows(plan)]
    return {
        "Pin points (planar x, z in each body frame)": rows,
        "Cylinders": cyl_rows,
        "Passive joint ranges (URDF limits)": lim_rows,
        "Masses (kg), CoM (m, link frame), inertia about the CoM (ixx, iyy, izz, ixz; kg m2)": mass_rows,
        "Hydraulics, swing, bucket (machine.toml)": mach_rows,
    }


_UNITS = {
    "relief_pressure": "Pa",
    "pump_flow": "m3/s",
    "max_total_flow": "m3/s",
    "engine_power": "W",
    "power_limit": "W",
    "max_torque": "N m",
    "max_speed": "rad/s",
    "max_flow": "m3/s",
    "motor_displacement": "m3/rev",
    "width": "m",
    "inner_width": "m",
    "capacity": "m3",
    "struck_capacity": "m3",
    "soil_centroid": "m",
    "soil_gyration": "m2/kg",
    "soil_density": "kg/m3",
}


def _machine_rows(plan: ModelPlan) -> list[tuple[str, str]]:
    rows = []
    for table, values in (("hydraulics", plan.hydraulics), ("swing", plan.swing), ("bucket", plan.bucket)):
        for k, v in values.items():
            if isinstance(v, np.ndarray):
                v = "[" + ", ".join(fmt(x) for x in np.ravel(v)) + "]" if v.ndim == 1 else f"{len(v)} points"
            else:
                v = f"{v:.6g}"
            rows.append((f"{table}.{k}", f"{v} {_UNITS.get(k, '')}".strip()))
    return rows
