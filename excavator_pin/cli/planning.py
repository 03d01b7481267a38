"""Commands that plan: plan, compare-operator."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from ..errors import ExcavatorPinError
from ._common import (
    MODEL_HELP,
    OPERATOR_FILES,
    PLAN_FILES,
    _outside_libraries,
    _version,
)


def _holds_success(folder: Path) -> bool:
    try:
        return bool(json.loads((folder / "result.json").read_text()).get("success"))
    except (OSError, ValueError, AttributeError):
        return False


def _failed_target(out: Path) -> Path:
    """A folder for a failed plan beside ``out`` that holds no successful plan."""
    k = 1
    while True:
        cand = out.with_name(f"{out.name}-failed" + (f"-{k}" if k > 1 else ""))
        if not _holds_success(cand):
            return cand
        k += 1


def _hydraulics_text(result) -> str:
    """Which hydraulics planned the cycle, for the header: "circuit hydraulics, power mode" / "table1 hydraulics"."""
    h = result.hydraulics or {}
    kind = h.get("model")
    if not kind:
        return ""
    return f"{kind} hydraulics" + (f", {h['work_mode']} mode" if kind == "circuit" and h.get("work_mode") else "")


def _energy_note(result, model) -> str:
    """Where the energy line's figures come from when it is not the plan's own calibrated circuit: the
    design-rule default circuit (no ``[circuit]`` in machine.toml), or the circuit after a Table-1 plan."""
    if model is not None:
        from ..circuitspec import circuit_spec

        if not any(str(v).startswith("[machine.toml]") for v in circuit_spec(model).sources.values()):
            return " (through the design-rule default circuit, uncalibrated)"
    return " (bookkept through the circuit)" if (result.hydraulics or {}).get("model") == "table1" else ""


def _print_cycle(result, model_name: str, model=None) -> None:
    """The plan's summary; ``model`` (optional) lets the energy line say when its circuit is uncalibrated."""
    from ..cycle import phase_flags

    how = "; ".join(x for x in (result.script or "script built in code", _hydraulics_text(result)) if x)
    print(f"{result.mode} cycle for {model_name} ({how}):")
    for p in result.phases:
        status = "ok  " if p.success else "FAIL"
        flags = [f for f in phase_flags(p) if f != "FAILED"]
        print(
            f"  {status} {p.phase:<6} tf {p.tf:6.3f} s  avg ||tau/tau_max||^2 {p.avg_sq_torque:.4f}  "
            f"active: {', '.join(p.active_constraints) or '-'}  ({p.iterations} it, {p.solve_time:.2f} s)"
            + "".join(f"  [{f}]" for f in flags)
        )
        if not p.success or flags:
            print(f"       {p.message}")
    solve = sum(p.solve_time for p in result.phases)
    if result.success:
        print(
            f"  cycle: {result.duration:.3f} s, avg ||tau/tau_max||^2 {result.avg_sq_torque:.4f}, "
            f"solve time {solve:.1f} s"
        )
        e = result.energy
        if e:
            per = f", {e['fuel_l_per_m3']:.3f} L/m3" if e.get("fuel_l_per_m3") else ""
            note = _energy_note(result, model)
            print(
                f"  energy{note}: engine {e['engine'] / 1e3:,.0f} kJ, fuel {e['fuel_l'] * 1e3:.0f} mL{per}; work "
                f"{e['work'] / 1e3:,.0f} kJ, losses {e['losses'] / 1e3:,.0f} kJ (throttling "
                f"{e['throttling'] / 1e3:,.0f}, pump {e['pump'] / 1e3:,.0f}, friction {e['friction'] / 1e3:,.0f}, "
                f"relief {e['relief'] / 1e3:,.0f})"
            )
        if result.mode == "min-energy":
            print("  minimised: the engine energy above; avg ||tau/tau_max||^2 is shown for comparison only")
    else:
        bad = [p.phase for p in result.phases if not p.success]
        print(
            f"  cycle: FAILED ({len(bad)} of {len(result.phases)} phases: {', '.join(bad)}); this is not a valid "
            f"plan (solve time {solve:.1f} s)"
        )


def _script_with_hydraulics(model, args: argparse.Namespace):
    """The motion script with ``--hydraulics`` / ``--work-mode`` over its ``[hydraulics]`` table."""
    from dataclasses import replace

    from ..cycle import ScriptError, load_script

    if args.script is None and model.folder is not None and not (model.folder / "cycle.toml").is_file():
        cycle = model.folder / "cycle.toml"
        raise ScriptError(
            f"{cycle}: the model {model.name} has no default motion script cycle.toml; give one with --script "
            f"(draft one: excavator-pin draft-script --model {model.folder} --out {cycle})"
        )
    script = load_script(model, args.script)
    kind = args.hydraulics if args.hydraulics is not None else script.hydraulics
    work_mode = args.work_mode if args.work_mode is not None else script.work_mode
    if kind == "table1" and work_mode != "power":
        where = "--work-mode" if args.work_mode is not None else f"{script.path}: [hydraulics] work_mode"
        raise ScriptError(
            f"{where} = {work_mode!r} with the Table-1 hydraulics: they have no work modes (one power limit); "
            "use --hydraulics circuit or leave the work mode out"
        )
    return replace(script, hydraulics=kind, work_mode=work_mode)


def _reserve_option(args: argparse.Namespace) -> float | str | None:
    """``--reserve``: None, a fraction 0.5 .. 1, or "auto" (the search options only with auto)."""
    value = args.reserve
    if value is not None and value.strip().lower() == "auto":
        return "auto"
    given = [o for o, v in (("--reserve-min", args.reserve_min), ("--reserve-step", args.reserve_step),
                            ("--reserve-search", args.reserve_search), ("--track-tolerance", args.track_tolerance),
                            ("--track-phases", args.track_phases))
             if v is not None]  # fmt: skip
    if given:
        raise ExcavatorPinError(f"{', '.join(given)}: only with --reserve auto")
    if value is None:
        return None
    from ..reservesearch import check_reserve

    try:
        return check_reserve(float(value), "--reserve")
    except ValueError:
        raise ExcavatorPinError(f"--reserve {value!r}: expected a fraction from 0.5 to 1 or auto") from None


#: the default --duration-cap (a factor on each phase's minimum time)
DURATION_CAP = 1.1


def _duration_cap_option(args: argparse.Namespace) -> float:
    """``--duration-cap``: only where it has an effect (min-energy with a min-time mode), a factor >= 1."""
    value = args.duration_cap
    if value is None:
        return DURATION_CAP
    mode = args.mode or ("min-torque" if args.objective else "min-time")
    if args.objective != "min-energy":
        raise ExcavatorPinError("--duration-cap: only with --objective min-energy (and a min-time mode)")
    if mode == "min-torque":
        raise ExcavatorPinError(
            "--duration-cap: not with --mode min-torque (it plans at the script's durations); use --mode min-time "
            "or min-time-direct"
        )
    if not (math.isfinite(value) and value >= 1.0):
        raise ExcavatorPinError(f"--duration-cap {value!r}: expected a factor >= 1 of each phase's minimum time")
    return value


def _script_with_reserve(model, script, reserve: float):
    """The script with ``--reserve`` over every phase's ``[constraints] reserve`` (circuit hydraulics only)."""
    from ..circuitspec import circuit_spec
    from ..reservesearch import with_reserve

    kind = script.hydraulics if script.hydraulics is not None else circuit_spec(model).model
    if kind != "circuit":
        raise ExcavatorPinError(
            f"--reserve: the plan uses the {kind!r} hydraulics, whose rows have no reserve (it holds the circuit's "
            "pressure and pump-torque rows); use --hydraulics circuit or leave --reserve out"
        )
    return with_reserve(script, reserve)


def _plan(args: argparse.Namespace) -> int:
    from ..cycle import plan_cycle
    from ..model import load_model
    from ..outputs import StagedFolder

    reserve = _reserve_option(args)
    args.duration_cap = _duration_cap_option(args)
    if reserve == "auto":
        if args.hydraulics not in (None, "circuit"):
            raise ExcavatorPinError(
                f"--hydraulics {args.hydraulics} with --reserve auto: the reserve search needs the circuit hydraulics "
                "(the reserve holds the circuit's pressure and pump-torque rows, and the forward simulation runs "
                "through the circuit); use --hydraulics circuit or leave --hydraulics out"
            )
        from .hydraulic import plan_reserve_auto

        return plan_reserve_auto(args)
    out = Path(args.out)
    _outside_libraries(out, "the plan")
    with StagedFolder(out, known=PLAN_FILES, marker=f"excavator-pin {_version()} plan") as stage:
        args.stage = stage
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
            mode = args.mode or ("min-torque" if args.objective else "min-time")
            script = _script_with_hydraulics(model, args)
            if reserve is not None:
                script = _script_with_reserve(model, script, reserve)
            result = plan_cycle(
                model, script, mode, progress=progress, objective=args.objective, duration_cap=args.duration_cap
            )
            if reserve is not None:
                result.hydraulics = {**result.hydraulics, "reserve": reserve}
        finally:
            if bar is not None:
                bar.update(4 - bar.n)
                bar.close()
        _print_cycle(result, model.name, model)  # (the script's warnings were logged when it was read)
        result.save(stage.path)
        written = ["result.json", "trajectory.csv", "result.npz"]
        if not args.no_figures:
            from ..report import plot_cycle

            written += [p.name for p in plot_cycle(model, result, stage.path)]
        if args.html:
            from ..viz import export_html

            export_html(model, result, stage.path / "cycle.html")
            written.append("cycle.html")
        target = out
        if not result.success and not args.force and _holds_success(out):
            target = _failed_target(out)
        final = stage.commit(target)
    print(f"wrote {', '.join(f'{final}/{w}' for w in written)}")
    if not result.success:
        if final != out:
            print(
                f"excavator-pin: error: planning failed in {', '.join(p.phase for p in result.phases if not p.success)}"
                f"; {out} holds a successful plan and was kept as it was; the failed plan went to {final} "
                f"(--force replaces {out} with it)",
                file=sys.stderr,
            )
        else:
            bad = [p for p in result.phases if not p.success]
            first = " ".join(bad[0].message.split())
            print(
                f"excavator-pin: error: planning failed in {', '.join(p.phase for p in bad)} (script "
                f"{result.script or 'the default'}; the plan in {final} is marked FAILED): {bad[0].phase}: {first}",
                file=sys.stderr,
            )
        return 1
    return 0


def _compare_operator(args: argparse.Namespace) -> int:
    from ..comparison import compare_operator
    from ..logs import read_log
    from ..model import load_model
    from ..outputs import StagedFolder
    from ..report import plot_cycle

    if args.cycle < 0:
        raise ExcavatorPinError(
            f"--cycle: expected a whole number >= 0 (0 = the first complete cycle), got {args.cycle}"
        )
    _outside_libraries(args.out, "the comparison")
    with StagedFolder(args.out, known=OPERATOR_FILES, marker=f"excavator-pin {_version()} compare-operator") as st:
        args.stage = st
        model = load_model(args.model)
        log = read_log(args.log, model, columns=args.map)
        cmp_ = compare_operator(model, log, args.script, cycle=args.cycle, table1=args.table1)
        cmp_.save(st.path)
        op = (cmp_.operator_t, cmp_.operator_qa, cmp_.operator_tau)
        plot_cycle(model, cmp_.min_torque, st.path / "min_torque", operator=op)
        plot_cycle(model, cmp_.min_time, st.path / "min_time", operator=op)
        out = st.commit()
    print(cmp_.markdown())
    print(f"wrote {out}/comparison.md, {out}/comparison.json, {out}/min_torque/, {out}/min_time/")
    return 0 if cmp_.success else 1


def add_commands(sub) -> None:
    """Add this module's subcommands to the ``excavator-pin`` parser."""
    plan = sub.add_parser("plan", help="plan a truck-loading cycle (minimum time or minimum torque)")
    plan.add_argument("--script", default=None, help="motion script TOML (default: the model's cycle.toml)")
    plan.add_argument(
        "--mode",
        default=None,
        choices=["min-time", "min-torque", "min-time-direct"],
        help="min-time (the default): line search on each phase's duration (the paper's method); min-time-direct: "
        "the duration as a decision variable (faster); min-torque: the script's durations",
    )
    plan.add_argument(
        "--objective",
        default=None,
        choices=["min-energy"],
        help="min-energy: minimum engine energy through the circuit instead of the mode's objective, at the "
        "script's durations (the default, = --mode min-torque), or with --mode min-time / min-time-direct at "
        "--duration-cap x each phase's minimum time of the direct formulation (min-time-direct's, with either "
        "mode; not min-time's line search)",
    )
    plan.add_argument(
        "--duration-cap",
        type=float,
        default=None,
        help="with --objective min-energy and a min-time mode: each phase's duration as a factor (>= 1) of its "
        "minimum time by the direct formulation (min-time-direct's, also with --mode min-time) (default 1.1)",
    )
    plan.add_argument(
        "--hydraulics",
        default=None,
        choices=["circuit", "table1"],
        help="hydraulic model of the constraints and of the pressures written (default: the script's [hydraulics] "
        "model, else the machine's)",
    )
    plan.add_argument(
        "--work-mode",
        default=None,
        choices=["power", "heavy", "economy"],
        help="the circuit's work mode (engine speed and pump torque; default: the script's [hydraulics] work_mode, "
        "else power)",
    )
    plan.add_argument("--out", required=True, help="output folder (replaced as a whole at the end)")
    plan.add_argument("--html", action="store_true", help="also write a standalone animated cycle.html")
    plan.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    plan.add_argument(
        "--force",
        action="store_true",
        help="replace a successful plan in --out with a failed one (without it, a failed plan goes to OUT-failed)",
    )
    plan.add_argument(
        "--reserve",
        default=None,
        metavar="R|auto",
        help="hydraulic reserve: plan at R (0.5 .. 1) of the circuit's pressure and pump-torque limits in every "
        "phase (over the script's [constraints] reserve), or auto: search the largest reserve whose plan the "
        "forward simulation (simulate) tracks; --out then also holds reserve_search.json and attempts/",
    )
    plan.add_argument(
        "--reserve-min", type=float, default=None, help="with --reserve auto: the smallest reserve tried (default 0.5)"
    )
    plan.add_argument(
        "--reserve-step",
        type=float,
        default=None,
        help="with --reserve auto: the bisection stops at a bracket this narrow (default 0.05)",
    )
    plan.add_argument(
        "--reserve-search",
        default=None,
        choices=["per-phase", "uniform"],
        help="with --reserve auto: one reserve per phase (default; each failing phase bisected alone, the whole "
        "cycle simulated at the end) or one for the whole cycle",
    )
    plan.add_argument(
        "--track-tolerance",
        type=float,
        default=None,
        help="with --reserve auto: largest acceptable stroke error in the simulation, mm (default 50; swing 2 deg)",
    )
    plan.add_argument(
        "--track-phases",
        default=None,
        help="with --reserve auto: simulate only these consecutive phases, e.g. lift,dump (a quicker check; the "
        "verdict then covers them only; default: the whole cycle)",
    )
    plan.add_argument("--model", default=None, help=MODEL_HELP)
    plan.set_defaults(func=_plan, out_kind="folder")

    co = sub.add_parser("compare-operator", help="operator's logged cycle vs minimum torque and minimum time (Table 5)")
    co.add_argument("--log", required=True, help="phase-labelled field log CSV")
    co.add_argument("--script", default=None, help="motion script for terrain, soil, limits (default: the model's)")
    co.add_argument("--cycle", type=int, default=0, help="which complete cycle of the log (0 = the first)")
    co.add_argument(
        "--table1",
        action="store_true",
        help="also plan both criteria with the paper's Table-1 hydraulics (energy and fuel alongside, through the "
        "circuit; in comparison.md / .json)",
    )
    co.add_argument("--out", required=True, help="output folder (replaced as a whole at the end)")
    co.add_argument("--model", default=None, help=MODEL_HELP)
    co.add_argument("--map", default=None, help="column map (TOML) for a log not in our CSV format (see log-convert)")
    co.set_defaults(func=_compare_operator, out_kind="folder")
