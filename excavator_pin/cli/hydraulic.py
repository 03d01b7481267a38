"""Commands about the hydraulic circuit: stroke-times, simulate."""

from __future__ import annotations

import argparse

from ._common import MODEL_HELP, _outside_libraries


def _stroke_times(args: argparse.Namespace) -> int:
    from ..circuitspec import circuit_spec
    from ..errors import ExcavatorPinError
    from ..model import load_model
    from ..outputs import dumps
    from ..stroketimes import R300LC9S_BAND, factory_band, stroke_times

    if args.table1 and args.mode != "power":
        raise ExcavatorPinError(
            f"--mode {args.mode} with --table1: the paper's Table-1 limits have no work modes (the times would be "
            "power mode's); drop --table1 to time the work modes through the circuit"
        )
    model = load_model(args.model)
    results = stroke_times(model, args.mode, table1=args.table1)
    # the published band is a 30 t class machine's, in P (power) mode only, judged for a calibrated circuit
    choice = factory_band(model, args.mode)
    band = choice.band is not None
    verdict = {
        name: abs(r.time - R300LC9S_BAND[name][0]) <= R300LC9S_BAND[name][1] + 1e-12 for name, r in results.items()
    }
    if args.json:
        d = {name: r.time for name, r in results.items()}  # the tests' times (s) at the top level, as before
        d.update(
            unit="s",
            model=model.name,
            mode=args.mode,
            hydraulics="table1" if args.table1 else "circuit",
            limited_by={name: r.limit for name, r in results.items()},
            band=(
                {"name": "R300LC-9S P mode", "inside": verdict if choice.judged else None, "note": choice.note}
                if band
                else None
            ),
        )
        print(dumps(d, indent=2))
        return 0
    spec = circuit_spec(model)
    how = "Table-1 idealisation" if args.table1 else f"circuit model, {args.mode} mode"
    rpm = spec.engine_speed[args.mode] * 60 / (2 * 3.141592653589793)
    print(f"{model.name}: no-load stroke times ({how}; engine {rpm:.0f} rpm), 1-D time-optimal integration")
    print(f"  {'test':<12} {'time (s)':>8}   " + (f"{'R300LC-9S band (P mode)':<24} " if band else "") + "limited by")
    for name, r in results.items():
        c, tol, _ = R300LC9S_BAND[name]
        inside = ("inside" if verdict[name] else "OUTSIDE") if choice.judged else "(reference)"
        shown = f"{c:4.1f} +- {tol:.1f} s {inside:<10} " if band else ""
        print(f"  {name:<12} {r.time:8.2f}   {shown}{r.limit}")
    if band:
        print("  band: Hyundai R300LC-9S operational performance test, P mode (models/excavator_30t/README.md)")
    if choice.note:
        print(f"  {choice.note}")
    return 0


def _phase_list(text: str, option: str) -> tuple[str, ...]:
    """A comma list of phase names (``--phases``, ``--track-phases``)."""
    from ..errors import ExcavatorPinError
    from ..script import PHASE_ORDER
    from ..simplan import check_phases

    phases = tuple(p.strip() for p in text.split(",") if p.strip())
    if not phases or any(p not in PHASE_ORDER for p in phases):
        raise ExcavatorPinError(f"{option}: expected a comma list out of {', '.join(PHASE_ORDER)}, got {text!r}")
    return check_phases(phases, option)


def _simulate(args: argparse.Namespace) -> int:
    import math
    from pathlib import Path

    from ..errors import ExcavatorPinError
    from ..logs import write_log
    from ..outputs import atomic_path, dumps
    from ..simplan import plan_script
    from ..simulate import SimulationOptions, simulate_cycle
    from .results import _load_result

    if not (args.wall_limit > 0 and math.isfinite(args.wall_limit)):
        raise ExcavatorPinError(f"--wall-limit: expected a positive number of seconds, got {args.wall_limit}")
    if not (args.tolerance > 0 and math.isfinite(args.tolerance)):
        raise ExcavatorPinError(f"--tolerance: expected a positive stroke error in mm, got {args.tolerance}")
    if args.log is not None and Path(args.log).is_dir():
        raise ExcavatorPinError(f"--log: {args.log} is a folder; give the CSV file to write")
    result, model = _load_result(args)
    if not result.success:
        from ._common import _warn

        _warn(f"{args.result_dir}: the plan itself failed ({result.failure}); simulating it anyway")
    phases = None
    if args.phases is not None:
        phases = _phase_list(args.phases, "--phases")
    script = plan_script(model, result, args.result_dir)  # the result folder's, checked by its recorded hash
    if args.log is not None:
        from ..logs import HEADER

        out = Path(args.log)
        if not out.absolute().parent.is_dir():
            raise ExcavatorPinError(f"--log {args.log}: the folder {out.absolute().parent} does not exist")
        if out.is_file():
            with open(out, errors="replace") as fh:
                if not fh.readline().startswith(HEADER):
                    raise ExcavatorPinError(
                        f"--log {args.log}: exists and is not a field log written by excavator-pin; "
                        "it would be overwritten: choose another file name"
                    )
    opt = SimulationOptions(wall_limit=args.wall_limit, tol_stroke=args.tolerance / 1e3, mode=args.mode, phases=phases)
    sim = simulate_cycle(model, result, opt, script=script)
    if args.log is not None and len(sim.t) > 1:
        log = sim.field_log(model, [f"simulated from {args.result_dir} ({result.mode}), {args.mode} mode"])
        with atomic_path(args.log) as tmp:
            write_log(log, tmp)
    d = sim.to_dict()
    if args.json:
        print(dumps(d, indent=2))
        return 1 if sim.failed else 0
    for line in _simulation_lines(d, model.name, args.result_dir, result.mode, args.tolerance):
        print(line)
    if args.log is not None and len(sim.t) > 1:
        print(f"  wrote {args.log}")
    if sim.verdict == "UNFINISHED":
        print("UNFINISHED (not a pass): " + "; ".join(sim.reasons))
        return 1
    if sim.failed:
        print("FAILED-to-track: " + "; ".join(sim.reasons))
        return 1
    print("tracked: the circuit follows the plan within the tolerance and no relief opened")
    return 0


def _num(x, fmt: str, unit: str = "") -> str:
    """``x`` formatted, or "not reached" for a figure the run did not reach (None / NaN)."""
    import math

    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "not reached"
    return f"{x:{fmt}}{unit}"


def _simulation_lines(d: dict, name: str, folder, mode: str, tol_mm: float) -> list[str]:
    """The text summary of ``SimulationResult.to_dict`` (figures not reached say so)."""
    import math

    def ok(x) -> bool:
        return x is not None and math.isfinite(x)

    span = f"{d['planned_duration_s']:.2f} s"
    if not d["finished"]:
        span = f"{_num(d['duration_s'], '.2f', ' s')} of {span} simulated"
    out = [
        f"{name}: forward simulation of {folder} ({mode}, {span}) through",
        "  the dynamic circuit (oil compressibility, valve orifices, LS pumps) and the closed-chain rigid bodies",
        f"  tracking error (tolerance {tol_mm:.0f} mm, {d['tolerance']['swing_deg']:.1f} deg)"
        + (":" if d["finished"] else ", over the samples reached:"),
    ]
    for joint, e in d["tracking_mm"].items():
        out.append(f"    {joint:<7} max {_num(e['max'], '7.1f', ' mm')}   RMS {_num(e['rms'], '6.1f', ' mm')}")
    sw = d["swing_deg"]
    out.append(f"    swing   max {_num(sw['max'], '7.2f', ' deg')}  RMS {_num(sw['rms'], '6.2f', ' deg')}")
    worst = [
        f"{ph} {max(e['stroke_max_mm'].values()):.1f} mm, {e['swing_max_deg']:.1f} deg"
        for ph, e in d["per_phase"].items()
    ]
    worst += [f"{ph} not reached" for ph in d.get("phases_not_reached", [])]
    out.append("  worst per phase: " + "; ".join(worst))
    out.append("  peak pressures:")
    for relief, e in d["peak_pressure_MPa"].items():
        flag = "  OPENED" if ok(e["peak"]) and e["peak"] > e["setting"] else ""
        out.append(f"    {relief:<32} {_num(e['peak'], '6.2f', ' MPa')} (setting {e['setting']:.2f}){flag}")
    part = "" if d["finished"] else " over the samples reached"
    whole = "" if d["finished"] else f" over all {d['planned_duration_s']:.2f} s"
    relief = _num(d["relief_energy_kJ"], ",.1f", " kJ")
    out.append(
        f"  pump hydraulic energy {_num(d['pump_energy_kJ'], ',.0f', ' kJ')}{part} (the plan's steady-state "
        f"circuit{whole}: {d['planned_pump_energy_kJ']:,.0f} kJ); through the reliefs {relief}"
    )
    out.append(f"  wall time {d['wall_time_s']:.1f} s, {d['rhs_evaluations']} right-hand sides")
    return out


#: what plan --reserve auto leaves in --out besides the plan's own files
SEARCH_FILES = ("reserve_search.json", "reserve_search.md", "simulation.json", "attempts")


def plan_reserve_auto(args: argparse.Namespace) -> int:
    """``plan --reserve auto``: the reserve search (:mod:`excavator_pin.reservesearch`); exit 1 when nothing tracks.

    The attempts go to ``OUT.attempts/`` as each finishes (a rerun reuses them; an earlier output's
    ``attempts/`` seeds it) and into ``OUT/attempts/`` at the end; ``OUT`` holds the chosen plan as a ``plan``
    folder, or, when no tried reserve tracks, only the record (marked FAILED).
    """
    import json
    import math
    import shutil
    import sys
    from pathlib import Path

    from ..errors import ExcavatorPinError
    from ..model import load_model
    from ..outputs import MARKER, StagedFolder, write_json, write_text
    from ..reservesearch import RECORD, ReserveSearchOptions, check_inputs, search_reserve
    from ..simulate import SimulationOptions
    from ._common import PLAN_FILES, _version
    from .planning import _failed_target, _holds_success, _print_cycle, _script_with_hydraulics

    tol_mm = 50.0 if args.track_tolerance is None else args.track_tolerance
    if not (tol_mm > 0 and math.isfinite(tol_mm)):
        raise ExcavatorPinError(f"--track-tolerance: expected a positive stroke error in mm, got {tol_mm}")
    settings = {
        "--reserve-min": ("r_min", args.reserve_min),
        "--reserve-step": ("tolerance", args.reserve_step),
        "--reserve-search": ("strategy", args.reserve_search),
    }
    kw = {name: v for name, v in settings.values() if v is not None}
    phases = None
    if args.track_phases is not None:
        phases = _phase_list(args.track_phases, "--track-phases")
    try:
        opt = ReserveSearchOptions(simulation=SimulationOptions(tol_stroke=tol_mm / 1e3, phases=phases), **kw)
    except ExcavatorPinError as exc:
        option = next((o for o, (name, v) in settings.items() if v is not None and str(exc).startswith(name)), "")
        raise ExcavatorPinError(f"{option}: {exc}" if option else str(exc)) from None
    out = Path(args.out)
    _outside_libraries(out, "the plan")
    work = out.with_name(f"{out.name}.attempts")

    def say(text: str) -> None:
        print(f"excavator-pin: reserve search: {text}", file=sys.stderr, flush=True)

    known = (*PLAN_FILES, *SEARCH_FILES)
    with StagedFolder(out, known=known, marker=f"excavator-pin {_version()} plan --reserve auto") as stage:
        args.stage = stage
        model = load_model(args.model)
        script = _script_with_hydraulics(model, args)
        mode = args.mode or ("min-torque" if args.objective else "min-time")
        check_inputs(model, script, mode)
        if not work.exists() and (out / MARKER).is_file() and (out / "attempts").is_dir():
            shutil.copytree(out / "attempts", work)  # an earlier search's attempts: reused where they fit
        say(f"each attempt is written to {work}/ as it finishes (a rerun reuses them)")
        rec, chosen = search_reserve(
            model, script, mode, opt, objective=args.objective, duration_cap=args.duration_cap, workdir=work,
            progress=say,
        )  # fmt: skip
        (stage.path / "attempts").mkdir()
        for name in dict.fromkeys(n for a in rec.attempts for n in (a.plan, a.simulation) if n):
            copy = shutil.copytree if (work / name).is_dir() else shutil.copy2
            copy(work / name, stage.path / "attempts" / name)  # this search's attempts only
        rec.save(stage.path / RECORD)
        write_text(stage.path / "reserve_search.md", "\n".join(rec.lines()) + "\n")
        written = [RECORD, "reserve_search.md", "attempts/"]
        if chosen is not None:
            best = rec.best
            _print_cycle(chosen, model.name, model)
            chosen.save(stage.path)
            summary = json.loads((stage.path / "result.json").read_text())
            summary["reserve_search"] = {
                "verdict": "tracked",
                "reserve": best.reserves,
                "attempt": best.index,
                "record": RECORD,
                "tracking": {k: best.tracking.get(k) for k in ("tracking_mm", "swing_deg", "peak_pressure_MPa")},
            }
            write_json(stage.path / "result.json", summary)
            write_json(stage.path / "simulation.json", best.tracking)
            written += ["result.json", "trajectory.csv", "result.npz", "simulation.json"]
            if not args.no_figures:
                from ..report import plot_cycle

                written += [p.name for p in plot_cycle(model, chosen, stage.path)]
            if args.html:
                from ..viz import export_html

                export_html(model, chosen, stage.path / "cycle.html")
                written.append("cycle.html")
        target = out
        if chosen is None and not args.force and _holds_success(out):
            target = _failed_target(out)
        final = stage.commit(target)
    shutil.rmtree(work, ignore_errors=True)  # they are in final/attempts now
    for line in rec.lines():
        print(line)
    print(f"wrote {', '.join(f'{final}/{w}' for w in written)}")
    if chosen is None:
        kept = f"; {out} holds a successful plan and was kept as it was" if final != out else ""
        print(
            f"excavator-pin: error: reserve search FAILED: no tried reserve (1 down to {opt.r_min:g}) gives a plan "
            f"that the circuit tracks; {final} holds the record and every attempt, no chosen plan{kept}",
            file=sys.stderr,
        )
        return 1
    return 0


def add_commands(sub) -> None:
    """Add this module's subcommands to the ``excavator-pin`` parser."""
    st = sub.add_parser(
        "stroke-times",
        help="no-load full-stroke times of each function and 3 swing revolutions (factory performance test)",
    )
    st.add_argument("--model", default=None, help=MODEL_HELP)
    st.add_argument(
        "--mode",
        default="power",
        choices=("power", "heavy", "economy"),
        help="work mode (default: power; the published band is P mode's; not with --table1)",
    )
    st.add_argument(
        "--table1", action="store_true", help="through the paper's Table-1 limits instead of the circuit (no modes)"
    )
    st.add_argument(
        "--json",
        action="store_true",
        help="print JSON: test -> time (s), with unit, model, mode, hydraulics, limited_by and band",
    )
    st.set_defaults(func=_stroke_times)
    sim = sub.add_parser(
        "simulate",
        help="run a planned cycle forward through the dynamic circuit and the rigid bodies (does the plan survive?)",
    )
    sim.add_argument("result_dir", metavar="RESULT_DIR", help="result folder of excavator-pin plan")
    sim.add_argument("--log", default=None, help="also write the simulated run as a field log CSV (our format)")
    sim.add_argument("--json", action="store_true", help="print the summary as JSON")
    sim.add_argument(
        "--model",
        default=None,
        help="model to simulate (default: the one the result was planned with, checked by its hash)",
    )
    sim.add_argument(
        "--mode", default="power", choices=("power", "heavy", "economy"), help="work mode (default: power)"
    )
    sim.add_argument(
        "--tolerance", type=float, default=50.0, help="largest acceptable stroke error, mm (default 50; swing 2 deg)"
    )
    sim.add_argument("--wall-limit", type=float, default=600.0, help="wall-time guard, s (default 600)")
    sim.add_argument(
        "--phases", default=None, help="simulate only these consecutive phases, e.g. dig,lift (default: the cycle)"
    )
    sim.set_defaults(func=_simulate)
