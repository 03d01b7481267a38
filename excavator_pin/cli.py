"""The ``excavator-pin`` command line. Units printed are SI (kg, m, Pa, W, N m).

Errors from the package (:class:`ExcavatorPinError`) are printed as one line on
stderr with exit status 2; no traceback.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path

from .errors import ExcavatorPinError

__all__ = ["main"]


def _info(args: argparse.Namespace) -> int:
    from .kinematics import workspace
    from .model import load_model

    model = load_model(args.model)
    summary = model.summary()
    ws = workspace(model)
    summary["workspace_m"] = ws.to_dict()
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    h = model.hydraulics
    print(f"{model.name}: {model.description}")
    print(f"  model folder      {model.folder}")
    print(f"  total mass        {model.total_mass:,.0f} kg (operating mass {model.operating_mass:,.0f} kg)")
    print(
        f"  tree              {model.nq} joints, {len(model.loops)} loops x {len(model.plane_axes)} constraints, "
        f"{model.na} actuated: {', '.join(model.actuated_joints)}"
    )
    print("  link masses (kg)  " + ", ".join(f"{k} {v:,.0f}" for k, v in summary["link_masses_kg"].items()))
    print(f"  relief pressure   {h.relief_pressure / 1e6:.1f} MPa")
    print(f"  pump flow         {h.max_total_flow * 60e3:.0f} L/min total")
    print(f"  power limit       {h.power_limit / 1e3:.0f} kW hydraulic (engine {h.engine_power / 1e3:.0f} kW)")
    print(
        f"  swing             {model.swing.max_torque / 1e3:.1f} kN m, "
        f"{model.swing.max_speed * 60 / (2 * math.pi):.1f} rpm"
    )
    for c in model.cylinders:
        print(
            f"  {c.name:<7} cylinder  {c.count} x {c.bore * 1e3:.0f}/{c.rod * 1e3:.0f} mm, "
            f"L {c.length_min:.3f} .. {c.length_max:.3f} m (stroke {c.stroke:.3f} m), "
            f"push {c.head_area * h.relief_pressure / 1e3:.0f} kN / pull {c.rod_area * h.relief_pressure / 1e3:.0f} kN"
        )
    print(f"  bucket            {model.bucket.capacity:.3f} m3 heaped, width {model.bucket.width:.2f} m")
    print("  workspace (computed from the model at zero swing):")
    print(f"    max digging reach  {ws.reach:.3f} m")
    print(f"    max digging depth  {ws.depth:.3f} m")
    print(f"    max cutting height {ws.cutting_height:.3f} m")
    print(f"    max dump height    {ws.dump_height:.3f} m")
    return 0


def _simulate_log(args: argparse.Namespace) -> int:
    from .logs import simulate_log, write_log
    from .model import load_model

    model = load_model(args.model)
    log = simulate_log(model, args.soil, cycles=args.cycles, noise=args.noise, seed=args.seed)
    write_log(log, args.out, pressure_unit=args.pressure_unit)
    n_dig = len(log.segments("dig"))
    print(f"wrote {args.out}: {len(log)} samples, {log.t[-1]:.1f} s, {n_dig} cycles (synthetic, soil {args.soil})")
    return 0


def _estimate_soil(args: argparse.Namespace) -> int:
    from .identify import estimate_soil
    from .logs import read_log
    from .model import load_model

    model = load_model(args.model)
    log = read_log(args.log, model)
    cycles = None if args.cycles == "all" else [int(c) for c in args.cycles.split(",")]
    est = estimate_soil(model, log, initial=args.initial, cycles=cycles, starts=args.starts, seed=args.seed)
    est.save(args.out)
    p = est.params
    print(f"wrote {args.out}")
    print(
        f"  delta {math.degrees(p.delta):.2f} deg, phi {math.degrees(p.phi):.2f} deg, "
        f"beta {math.degrees(p.beta):.2f} deg, gamma {p.gamma:.1f} kg/m3, c {p.c / 1e3:.2f} kPa"
    )
    print(
        f"  objective {est.objective:.4g} N s (start {args.initial}: {est.initial_objective:.4g} N s); "
        f"relative RMS force error " + ", ".join(f"{x:.3f}" for x in est.relative_rms_error)
    )
    for note in est.notes:
        print(f"  note: {note}")
    if not est.success:
        print("  warning: the best start did not converge (see 'message' in the soil file); the fit may be poor")
    return 0


def _compare(args: argparse.Namespace) -> int:
    from .identify import predict_forces
    from .logs import read_log
    from .model import load_model
    from .report import force_errors, plot_force_comparison, write_json

    model = load_model(args.model)
    log = read_log(args.log, model)
    pred = predict_forces(model, log, args.soil)
    meas = log.cylinder_forces(model)
    paths = plot_force_comparison(log.t, meas, pred, log.phase, args.out, title="simulated vs measured: ")
    errors = force_errors(meas, pred, log.phase)
    errors.update(log=str(args.log), soil=str(args.soil))
    write_json(f"{args.out}/force_errors.json", errors)
    print(f"wrote {', '.join(str(p) for p in paths)} and {args.out}/force_errors.json")
    for c, e in errors["all"].items():
        if isinstance(e, dict):
            print(f"  {c:<6} RMS error {e['rms_N'] / 1e3:8.2f} kN  ({100 * e['relative_rms']:.1f} % of RMS force)")
    return 0


def _plan(args: argparse.Namespace) -> int:
    from .cycle import plan_cycle
    from .model import load_model

    model = load_model(args.model)
    bar = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=4, desc="planning", unit="phase", file=sys.stderr)
    seen: list[str] = []

    def progress(phase: str, message: str) -> None:
        if bar is not None:
            if phase not in seen:
                if seen:
                    bar.update(1)
                seen.append(phase)
            bar.set_postfix_str(f"{phase}: {message}")

    try:
        result = plan_cycle(model, args.script, args.mode, progress=progress)
    finally:
        if bar is not None:
            bar.update(4 - bar.n)
            bar.close()
    result.save(args.out)
    print(f"{args.mode} cycle for {model.name} ({result.script}):")
    for p in result.phases:
        status = "ok  " if p.success else "FAIL"
        print(
            f"  {status} {p.phase:<6} tf {p.tf:6.3f} s  avg ||tau/tau_max||^2 {p.avg_sq_torque:.4f}  "
            f"active: {', '.join(p.active_constraints) or '-'}  ({p.iterations} it, {p.solve_time:.2f} s)"
        )
        if not p.success:
            print(f"       {p.message}")
    print(
        f"  cycle: {result.duration:.3f} s, avg ||tau/tau_max||^2 {result.avg_sq_torque:.4f}, "
        f"solve time {sum(p.solve_time for p in result.phases):.1f} s"
    )
    written = ["result.json", "trajectory.csv", "result.npz"]
    if not args.no_figures:
        from .report import plot_cycle

        written += [p.name for p in plot_cycle(model, result, args.out)]
    if args.html:
        from .viz import export_html

        export_html(model, result, f"{args.out}/cycle.html")
        written.append("cycle.html")
    print(f"wrote {', '.join(f'{args.out}/{w}' for w in written)}")
    if not result.success:
        print("excavator-pin: error: planning failed (see the messages above)", file=sys.stderr)
        return 1
    return 0


def _operator_qa(model, log_path):
    if log_path is None:
        return None
    from .logs import read_log

    return read_log(log_path, model).qa


def _export_html(args: argparse.Namespace) -> int:
    from .cycle import CycleResult
    from .model import load_model
    from .viz import export_html

    model = load_model(args.model)
    result = CycleResult.load(args.result_dir)
    out = args.out or f"{args.result_dir}/cycle.html"
    export_html(model, result, out, operator_qa=_operator_qa(model, args.log))
    print(f"wrote {out}")
    return 0


def _view(args: argparse.Namespace) -> int:
    from .cycle import CycleResult
    from .model import load_model
    from .viz import view

    model = load_model(args.model)
    result = CycleResult.load(args.result_dir)
    op = _operator_qa(model, args.log)

    def show(url):
        print(f"meshcat viewer: {url}  (Ctrl-C to stop)", flush=True)

    view(model, result, operator_qa=op, duration=args.duration, on_url=show)
    print("viewer stopped")
    return 0


def _compare_operator(args: argparse.Namespace) -> int:
    from .comparison import compare_operator
    from .logs import read_log
    from .model import load_model
    from .report import plot_cycle

    model = load_model(args.model)
    log = read_log(args.log, model)
    cmp_ = compare_operator(model, log, args.script, cycle=args.cycle)
    cmp_.save(args.out)
    plot_cycle(
        model,
        cmp_.min_torque,
        f"{args.out}/min_torque",
        operator=(cmp_.operator_t, cmp_.operator_qa, cmp_.operator_tau),
    )
    plot_cycle(
        model, cmp_.min_time, f"{args.out}/min_time", operator=(cmp_.operator_t, cmp_.operator_qa, cmp_.operator_tau)
    )
    print(cmp_.markdown())
    print(f"wrote {args.out}/comparison.md, {args.out}/comparison.json, {args.out}/min_torque/, {args.out}/min_time/")
    return 0 if cmp_.success else 1


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``excavator-pin``."""
    p = argparse.ArgumentParser(prog="excavator-pin", description="Dynamically optimal excavator motions.")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress to stderr")
    sub = p.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="summary of the machine model: masses, limits, workspace")
    info.add_argument("--model", default=None, help="model folder or machine.toml (default: shipped excavator_30t)")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.set_defaults(func=_info)

    model_help = "model folder or machine.toml (default: shipped excavator_30t)"
    sim = sub.add_parser("simulate-log", help="write a synthetic field log of operator-like cycles")
    sim.add_argument("--soil", required=True, help="soil preset name or soil JSON file")
    sim.add_argument("--cycles", type=int, default=8)
    sim.add_argument("--noise", type=float, default=0.02, help="relative pressure noise (fraction)")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--pressure-unit", default="bar", choices=["bar", "MPa", "Pa"])
    sim.add_argument("--out", required=True, help="output CSV")
    sim.add_argument("--model", default=None, help=model_help)
    sim.set_defaults(func=_simulate_log)

    est = sub.add_parser("estimate-soil", help="fit the five soil parameters to a field log's digging forces")
    est.add_argument("--log", required=True)
    est.add_argument("--out", required=True, help="output soil JSON")
    est.add_argument("--initial", default="loam", help="starting soil (preset or file)")
    est.add_argument("--cycles", default="0", help="digging intervals to fit: comma list (0 = first) or 'all'")
    est.add_argument("--starts", type=int, default=6, help="number of local searches")
    est.add_argument("--seed", type=int, default=0)
    est.add_argument("--model", default=None, help=model_help)
    est.set_defaults(func=_estimate_soil)

    cmp_ = sub.add_parser("compare", help="simulated vs measured cylinder forces along a log (PNG + JSON)")
    cmp_.add_argument("--log", required=True)
    cmp_.add_argument("--soil", required=True, help="soil preset name or soil JSON file")
    cmp_.add_argument("--out", required=True, help="output folder")
    cmp_.set_defaults(out_is_folder=True)
    cmp_.add_argument("--model", default=None, help=model_help)
    cmp_.set_defaults(func=_compare)

    plan = sub.add_parser("plan", help="plan a truck-loading cycle (minimum time or minimum torque)")
    plan.add_argument("--script", default=None, help="motion script TOML (default: the model's cycle.toml)")
    plan.add_argument(
        "--mode",
        default="min-time",
        choices=["min-time", "min-torque", "min-time-direct"],
        help="min-time: line search on each phase's duration (the paper's method); min-time-direct: the "
        "duration as a decision variable (faster); min-torque: the script's durations",
    )
    plan.add_argument("--out", required=True, help="output folder")
    plan.set_defaults(out_is_folder=True)
    plan.add_argument("--html", action="store_true", help="also write a standalone animated cycle.html")
    plan.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    plan.add_argument("--model", default=None, help=model_help)
    plan.set_defaults(func=_plan)

    co = sub.add_parser("compare-operator", help="operator's logged cycle vs minimum torque and minimum time (Table 5)")
    co.add_argument("--log", required=True, help="phase-labelled field log")
    co.add_argument("--script", default=None, help="motion script for terrain, soil, limits (default: the model's)")
    co.add_argument("--cycle", type=int, default=0, help="which complete cycle of the log (0 = first)")
    co.add_argument("--out", required=True)
    co.add_argument("--model", default=None, help=model_help)
    co.set_defaults(func=_compare_operator, out_is_folder=True)

    exp = sub.add_parser("export-html", help="standalone animated HTML of a planned cycle")
    exp.add_argument("result_dir")
    exp.add_argument("--out", default=None, help="output file (default RESULT_DIR/cycle.html)")
    exp.add_argument("--log", default=None, help="operator field log: draw its tip path in blue")
    exp.add_argument("--model", default=None, help=model_help)
    exp.set_defaults(func=_export_html)

    vw = sub.add_parser("view", help="live meshcat viewer playing a planned cycle in a loop")
    vw.add_argument("result_dir")
    vw.add_argument("--log", default=None, help="operator field log: draw its tip path in blue")
    vw.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)")
    vw.add_argument("--model", default=None, help=model_help)
    vw.set_defaults(func=_view)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(message)s")
    try:
        out = getattr(args, "out", None)
        if getattr(args, "out_is_folder", False) and out:
            if Path(out).exists() and not Path(out).is_dir():
                raise ExcavatorPinError(f"--out {out}: exists and is not a folder")
            try:  # before the work, so that a bad path does not lose it
                Path(out).mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise ExcavatorPinError(f"--out {out}: cannot create the folder: {exc}") from None
        elif out and Path(out).is_dir():
            raise ExcavatorPinError(f"--out {out}: is a folder, expected a file name")
        return int(args.func(args))
    except ExcavatorPinError as exc:
        print(f"excavator-pin: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"excavator-pin: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
