"""``build-model``: a complete model folder from a machine sheet, with its working range and design checks.

:func:`build_model` reads the sheet (:mod:`excavator_pin.sheet`, ``docs/sheet-format.md``),
designs the front (:mod:`excavator_pin.frontdesign`: scaled design rules of the
shipped 30 t linkage and a least-squares fit to the four working-range figures)
and the rest of the machine (:mod:`excavator_pin.machinedesign`), writes the files
(:mod:`excavator_pin.modelfiles`, :mod:`excavator_pin.drafts`) to a temporary
folder, loads them with :func:`~excavator_pin.model.load_model`, computes the
working range with :func:`~excavator_pin.kinematics.workspace` (what ``info``
reports) and the design checks (:func:`~excavator_pin.design.design_checks`),
and only then writes them into the output folder (each file atomically). If a
figure misses the sheet by more than 1 % (or the mass by more than 0.5 %, or a
cylinder is impossible) it raises :class:`BuildError` naming each miss, unless
``force=True``, which writes the closest model and keeps the misses as warnings.

An existing ``cycle.toml`` in the output folder is kept (it may hold your edits);
the new draft then goes to ``cycle.draft.toml`` if the kept one does not load
with the new model (``BuildReport.script`` says which to plan with). An output
folder holding the model of another machine (another ``[machine] name``) is
replaced only with ``force=True``. A designed model that does not load is
reported in the sheet's terms (its ``[circuit]`` key, or the sheet figures a
derived machine.toml value follows from).

The report (:class:`BuildReport`) and the README's tables of every number and its source are in
:mod:`excavator_pin.buildreport`.
"""

from __future__ import annotations

import logging
import tempfile
import time
from pathlib import Path

import numpy as np

from .buildreport import MASS_TOLERANCE, BuildReport, readme_sections
from .design import design_checks
from .drafts import draft_cycle, readme_text
from .errors import ExcavatorPinError
from .frontdesign import FIGURES, REF, TOLERANCE, BuildError, Scales, design_linkage, lever_checks
from .machinedesign import RULES, cylinder_plans, machine_values, mass_model, passive_limits
from .modelfiles import ModelPlan, loops_text, machine_text, urdf_text
from .outputs import write_text
from .sheet import Sheet, read_sheet

__all__ = ["BuildError", "BuildReport", "build_model", "reach_at_ground"]

log = logging.getLogger(__name__)
MODEL_FILES = ("excavator.urdf", "loops.toml", "machine.toml", "README.md")


def reach_at_ground(model, grid: int = 9, start: np.ndarray | None = None) -> float:
    """The model's reach at ground level (m): the largest tip distance from the swing axis with the tip on
    the ground plane, at zero swing.

    The route of :func:`~excavator_pin.kinematics.workspace`, independent of the closed form
    (:func:`excavator_pin.linkage.figures`): a ``grid``^3 scan of the stroke box through
    :func:`~excavator_pin.closure.close_loops` and Pinocchio's forward kinematics, then SLSQP on the
    strokes (maximise the tip's x with its z = 0) from the best few scan points near the ground, or only
    from ``start`` if given.

    Args:
        model: the excavator (:class:`~excavator_pin.model.ExcavatorModel`).
        grid: points per stroke in the scan.
        start: (3,) boom, arm and bucket strokes (m) to start from instead of the scan (the builder passes
            the closed form's configuration; the value is still Pinocchio's optimum).

    Returns:
        The reach at ground level (m); NaN if no pose puts the tip on the ground.
    """
    import pinocchio as pin
    from scipy.optimize import minimize

    from .closure import close_loops

    lo, hi = model.qa_lower[1:], model.qa_upper[1:]
    m, d = model.pin_model, model.pin_data

    def tip(s: np.ndarray) -> np.ndarray:
        q = close_loops(model, np.concatenate([[0.0], np.clip(s, lo, hi)]))
        pin.framesForwardKinematics(m, d, q)
        return d.oMf[model.tip_frame].translation.copy()

    if start is not None:
        starts = [np.clip(np.asarray(start, float), lo, hi)]
    else:
        axes = [np.linspace(lo[i], hi[i], grid) for i in range(3)]
        pts = np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1).T
        tips = np.array([tip(s) for s in pts])
        scale = float(np.ptp(tips[:, 2])) / (grid - 1)
        near = np.flatnonzero(np.abs(tips[:, 2]) <= 2.0 * scale)
        starts = [pts[i] for i in near[np.argsort(-tips[near, 0])][:4]]
    best = float("nan")
    for s0 in starts:
        res = minimize(
            lambda s: -tip(s)[0],
            s0,
            method="SLSQP",
            bounds=list(zip(lo, hi)),
            constraints=[{"type": "eq", "fun": lambda s: tip(s)[2]}],
            options={"ftol": 1e-12, "maxiter": 200},
        )
        p = tip(np.clip(res.x, lo, hi))
        if abs(p[2]) < 1e-6 and not p[0] <= best:
            best = float(p[0])
    return best


#: machine.toml values build-model derives by a rule: (table, key) -> the sheet figures ("table.key") it
#: follows from ("a|b": a if the sheet gives it, else b); for the messages of a model that does not load
DERIVED: dict[tuple[str, str], tuple[str, ...]] = {
    ("swing", "relief_pressure"): (
        "swing.torque",
        "swing.speed",
        "swing.max_flow|hydraulics.pump_flow",
        "swing.motor_displacement",
        "swing.reduction",
    ),
    ("swing", "motor_displacement"): ("swing.max_flow|hydraulics.pump_flow", "swing.speed", "swing.reduction"),
    ("swing", "max_flow"): ("hydraulics.pump_flow",),
    ("hydraulics", "max_total_flow"): ("hydraulics.pump_count", "hydraulics.pump_flow"),
    ("hydraulics", "power_limit"): ("hydraulics.engine_power",),
    ("bucket", "inner_width"): ("bucket.width",),
    ("bucket", "struck_capacity"): ("bucket.capacity",),
}
#: machine.toml keys copied from a sheet key of another name
SHEET_KEY = {("swing", "max_torque"): "torque", ("swing", "max_speed"): "speed"}


def _sheet_error(sh: Sheet, msg: str, machine_path: Path, notes: dict[str, str]) -> str:
    """The error of a designed model that does not load, told in the sheet's terms: its file, table and key
    (a ``[circuit]`` value, a figure copied from the sheet), or the sheet figures a derived value follows
    from; never the temporary folder's path."""
    import re

    where = str(sh.path) if sh.path is not None else "sheet"
    staged = f"{machine_path}: "
    if not msg.startswith(staged):
        return f"{where}: the designed model does not load: {msg.replace(str(machine_path.parent), '<model>')}"
    rest = msg[len(staged) :]
    if rest.startswith("[circuit]") or rest.startswith("[hydraulics] field 'model'"):
        return f"{where}: {rest.replace('[hydraulics] field', '[circuit] field', 1)}"
    m = re.match(r"\[(\w+)\] field '(\w+)'(.*)$", rest, flags=re.S)
    if m is None:
        return f"{where}: the designed model does not load: machine.toml: {rest}"
    table, key, tail = m.groups()
    tail = tail.lstrip(": ")
    source = notes.get(f"{table}.{key}", "")
    if source.startswith("[rule]") and (table, key) in DERIVED:
        given = []
        for names in DERIVED[(table, key)]:
            for name in names.split("|"):
                t, k = name.split(".")
                v = getattr(sh, t, {}).get(k)
                if v is not None:
                    given.append(f"[{t}] {k} = {v:g}")
                    break
        return (
            f"{where}: machine.toml [{table}] {key} is derived by the rule '{source[7:]}' from "
            f"{', '.join(given)}: {tail}; check those figures (SI units), or give [{table}] {key} in the sheet"
        )
    return f"{where}: [{table}] {SHEET_KEY.get((table, key), key)}: {tail}"


def _other_machine(out: Path, name: str) -> str:
    """What ``out/machine.toml`` holds if it is not the machine ``name`` ("" if none or the same)."""
    path = out / "machine.toml"
    if not path.is_file():
        return ""
    try:
        import tomllib
    except ImportError:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    try:
        old = tomllib.loads(path.read_text()).get("machine", {}).get("name")
    except (tomllib.TOMLDecodeError, AttributeError, UnicodeDecodeError):
        return "a machine.toml that does not read"
    return "" if old == name else (f"another machine ({old!r})" if isinstance(old, str) else "a machine with no name")


def build_model(sheet: str | Path | dict | Sheet, out: str | Path, *, force: bool = False) -> BuildReport:
    """Build a model folder from a machine sheet.

    Args:
        sheet: a sheet file (TOML), its contents as a dict, or a :class:`~excavator_pin.sheet.Sheet`.
        out: the model folder to write (created if missing; other files in it are left alone).
        force: write the closest model even when the sheet's figures cannot all be met, and replace a model
            of another machine (another ``[machine] name`` in ``out/machine.toml``).

    Returns:
        The :class:`BuildReport` (figures asked and achieved, errors, mass, warnings, build time, checks).

    Raises:
        SheetError: a bad sheet (file, table, key and what was expected).
        BuildError: the figures cannot all be met within 1 % (each miss named, with how much) and
            ``force`` is False, ``out`` holds a model of another machine and ``force`` is False, or the
            designed model does not load.
    """
    from .cycle import load_script
    from .kinematics import workspace
    from .model import load_model

    t0 = time.perf_counter()
    sh = sheet if isinstance(sheet, Sheet) else read_sheet(sheet)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ExcavatorPinError(f"{out}: exists and is not a folder")
    other = _other_machine(out, sh.name)
    if other and not force:
        raise BuildError(
            f"{out}: holds the model of {other}, not {sh.name!r}: give another --out, or force=True (--force) to "
            "replace it"
        )
    source = sh.path.name if sh.path is not None else "a sheet"
    sc = Scales.of(sh)
    design = design_linkage(sh)
    lk = design.linkage
    problems = lever_checks(lk)
    cyls = cylinder_plans(sh, lk, sc)
    bodies, bsrc = mass_model(sh, lk, sc, cyls)
    hyd, swing, bucket, notes = machine_values(sh, lk, sc)
    passive, psrc = passive_limits(sh, lk)
    for c in cyls:
        notes[f"cylinder.{c.name}.lengths"] = "[sheet [pins]]" if c.name in sh.pins.get("lengths", {}) else "[fit]"
        given = "max_flow" in sh.cylinders[c.name]
        notes[f"cylinder.{c.name}.max_flow"] = (
            "[sheet]" if given else ("[rule] all pumps" if c.name != "bucket" else "[rule] one pump")
        )
    description = sh.description or (
        f"{sh.operating_mass / 1e3:.1f} t class hydraulic excavator, {sh.working_range['boom_length']:g} m boom, "
        f"{sh.working_range['arm_length']:g} m arm, {sh.bucket['capacity']:g} m3 bucket"
    )
    plan = ModelPlan(
        name=sh.name,
        description=description,
        source=source,
        linkage=lk,
        passive=passive,
        bodies=bodies,
        cylinders=cyls,
        scales={"s": sc.s, "kb": sc.kb, "ka": sc.ka, "kk": float(np.hypot(*lk.T)) / REF["R"]},
        operating_mass=sh.operating_mass,
        hydraulics=hyd,
        swing=swing,
        bucket=bucket,
        notes=notes,
        circuit=dict(sh.circuit),
    )
    texts = {"excavator.urdf": urdf_text(plan), "loops.toml": loops_text(plan), "machine.toml": machine_text(plan)}
    w = sh.working_range
    kz = w["max_dumping_height"] / REF["dump"]
    with tempfile.TemporaryDirectory(prefix=".build-", dir=out.parent if out.parent.is_dir() else None) as tmp:
        tmp = Path(tmp)
        for name, text in texts.items():
            (tmp / name).write_text(text)
        try:
            model = load_model(tmp)
        except ExcavatorPinError as exc:
            raise BuildError(_sheet_error(sh, str(exc), tmp / "machine.toml", notes)) from None
        ws = workspace(model)
        ground = None
        if sh.reach_at_ground:
            from .kinematics import angles_to_strokes

            try:  # start from the closed form's configuration (a stroke end may round just outside: then scan)
                start = angles_to_strokes(model, design.figures.angles["reach_at_ground"])
            except ExcavatorPinError:
                start = None
            ground = reach_at_ground(model, start=start)
        kx = w.get("max_digging_reach", ws.reach) / REF["reach"]
        checks = design_checks(model)
        draft, draft_notes = draft_cycle(model, kx, kz, sh.name, source)
        existing = out / "cycle.toml"
        cycle_src = existing if existing.is_file() else tmp / "cycle.toml"
        if not existing.is_file():
            cycle_src.write_text(draft)
        try:
            load_script(model, cycle_src)
            cycle_problem = ""
        except ExcavatorPinError as exc:
            cycle_problem = str(exc).replace(str(tmp), str(out))
    model_forces = {"bucket_digging_force": checks.bucket_digging_force, "arm_crowd_force": checks.arm_crowd_force}
    forces = {k: (float(v), float(model_forces[k])) for k, v in sh.forces.items()}
    achieved = dict(zip(FIGURES, (ws.reach if ground is None else ground, ws.depth, ws.cutting_height, ws.dump_height)))
    asked = dict(zip(FIGURES, (float(x) for x in sh.targets)))
    errors = {k: 100.0 * (achieved[k] / asked[k] - 1.0) for k in FIGURES}
    mass_err = 100.0 * (model.total_mass / sh.operating_mass - 1.0)
    misses = [
        f"{key}: the model gives {achieved[k]:.3f} m, the sheet {asked[k]:.3f} m ({errors[k]:+.2f} %, more than 1 %)"
        for k, key in zip(FIGURES, sh.figure_keys)
        if not abs(errors[k]) <= 100 * TOLERANCE
    ]
    if abs(mass_err) > 100 * MASS_TOLERANCE:
        misses.append(f"total mass {model.total_mass:.1f} kg vs {sh.operating_mass:.1f} kg ({mass_err:+.2f} %)")
    misses += problems
    if misses and not force:
        raise BuildError(
            f"{sh.path or 'sheet'}: the sheet's numbers cannot all be met: "
            + "; ".join(misses)
            + " (build with force=True / --force to write the closest model)"
        )
    warnings = [*misses, *sh.warnings, *checks.warnings, *(f"draft cycle: {n}" for n in draft_notes)]
    if sh.circuit.get("model") == "circuit" and not set(sh.circuit) - {"model"}:
        warnings.append(
            f'{source}: [circuit] model = "circuit" and no other key: the circuit takes the design-rule defaults '
            "of excavator_pin.circuitspec (engine speeds, pump displacement, spool flows, regeneration), not "
            "calibrated to this machine (docs/sheet-format.md, [circuit])"
        )
    out.mkdir(parents=True, exist_ok=True)
    script = "cycle.toml"
    if existing.is_file():
        cycle_note = "kept the existing file" + (f" (it does not load: {cycle_problem})" if cycle_problem else "")
        if cycle_problem:
            texts["cycle.draft.toml"] = draft
            script = "cycle.draft.toml"
            cycle_note += "; the new draft is cycle.draft.toml"
            warnings.append(f"the kept cycle.toml does not load with the new model: {cycle_problem}")
    else:
        texts["cycle.toml"] = draft
        cycle_note = "new draft" + (f" (it does not load: {cycle_problem})" if cycle_problem else "")
        script = "" if cycle_problem else script
        if cycle_problem:
            warnings.append(f"the draft cycle.toml does not load: {cycle_problem}")
    info = {
        "name": sh.name,
        "description": description,
        "source": source,
        "figures": [
            (key, f"{asked[k]:.3f}", f"{achieved[k]:.3f}", f"{errors[k]:+.2f} %")
            for k, key in zip(FIGURES, sh.figure_keys)
        ],
        "mass": (sh.operating_mass, model.total_mass, mass_err),
        "sections": readme_sections(sh, design, passive, psrc, bodies, bsrc, plan),
        "rules": RULES,
        "checks": checks.lines(),
        "forces": [
            (k.replace("_", " "), f"{a / 1e3:,.1f}", f"{g / 1e3:,.1f}", f"{100 * (g / a - 1):+.1f} %")
            for k, (a, g) in forces.items()
        ],
        "warnings": warnings,
        "cycle_problem": cycle_problem,
        "cycle_note": "kept (written before this build)"
        if existing.is_file()
        else "a **draft** (the 30 t cycle scaled); check it before use",
        "notes": sh.notes,
        "reach_note": (
            f"The sheet gives the reach at ground level (the tip on the ground plane): the model's is computed "
            f"by `excavator_pin.builder.reach_at_ground`. `excavator-pin info` reports the largest reach at "
            f"any height, {ws.reach:.3f} m for this model."
            if ground is not None
            else ""
        ),
    }
    texts["README.md"] = readme_text(info)
    for name, text in texts.items():
        write_text(out / name, text)
    report = BuildReport(
        name=sh.name,
        sheet=str(sh.path) if sh.path is not None else None,
        out=str(out),
        asked=asked,
        achieved=achieved,
        errors_pct=errors,
        mass_asked=sh.operating_mass,
        mass_achieved=model.total_mass,
        mass_error_pct=mass_err,
        fitted={k: float(v) for k, v in design.params.items()},
        rule={k: float(v) for k, v in design.rule.items()},
        files=sorted(texts),
        cycle=cycle_note,
        warnings=warnings,
        forced=bool(misses),
        design=checks,
        forces=forces,
        reach_at_ground=sh.reach_at_ground,
        script=script,
    )
    report.build_time_s = time.perf_counter() - t0
    for wmsg in warnings:  # in the report (printed once by the CLI); logged for --verbose
        log.info("%s", wmsg)
    return report
