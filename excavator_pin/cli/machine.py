"""Commands about machine models: info, build-model, import, draft-script."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from ._common import (
    MODEL_HELP,
)


def _info(args: argparse.Namespace) -> int:
    from ..circuitspec import circuit_spec
    from ..design import design_checks
    from ..kinematics import workspace
    from ..model import load_model
    from ..outputs import dumps

    model = load_model(args.model)
    summary = model.summary()
    ws = workspace(model)
    summary["workspace_m"] = ws.to_dict()
    checks = None if args.no_checks else design_checks(model)
    if checks is not None:
        summary["design_checks"] = checks.to_dict()
    cs = circuit_spec(model)
    merged = [f for f, pumps in cs.pumps.items() if len(pumps) > 1]
    summary["circuit"] = {
        "planner_rows": cs.model,
        "pump_count": cs.pump_count,
        "engine_speed_rpm": {m: w * 60 / (2 * math.pi) for m, w in cs.engine_speed.items()},
        "ls_margin_pa": cs.ls_margin,
        "confluence": merged,
        "regeneration": {f: r for f, r in cs.regeneration.items() if r > 0},
        "sharing": cs.sharing,
        "priority": [list(rank) for rank in cs.priority],
    }
    if args.json:
        print(dumps(summary, indent=2))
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
    c_ = summary["circuit"]
    modes = ", ".join(f"{m} {rpm:,.0f} rpm" for m, rpm in c_["engine_speed_rpm"].items())
    ranks = " > ".join("/".join(rank) for rank in c_["priority"]) or "no priority valve"
    print(f"  hydraulics        planner rows: {c_['planner_rows']}; {c_['pump_count']} pumps; work modes {modes}")
    print(
        f"  circuit           LS margin {cs.ls_margin / 1e6:.1f} MPa; both pumps merged for "
        f"{', '.join(merged) or 'none'}; regeneration "
        f"{', '.join(f'{f} {r:.2f}' for f, r in c_['regeneration'].items()) or 'none'}; "
        f"sharing {c_['sharing']} ({ranks})"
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
    if checks is not None:
        for line in checks.lines():
            print(f"  {line}")
    return 0


def _import(args: argparse.Namespace) -> int:
    from ..importers import import_model
    from ..outputs import dumps

    report = import_model(args.source, args.map, args.out, force=args.force)
    if args.json:
        print(dumps(report.to_dict(), indent=2))
    else:
        for line in report.lines():
            print(line)
    return 0


def _draft_script(args: argparse.Namespace) -> int:
    from ..drafts import draft_script
    from ..model import load_model
    from ..outputs import write_text

    text = draft_script(load_model(args.model))
    if args.out is None:
        print(text, end="")
        return 0
    write_text(args.out, text)
    print(f"wrote {args.out} (a draft: check the poses, the truck and the durations before use)")
    return 0


def _build_model(args: argparse.Namespace) -> int:
    from ..builder import build_model
    from ..outputs import dumps

    report = build_model(args.sheet, args.out, force=args.force)
    if args.json:
        print(dumps(report.to_dict(), indent=2))
    else:
        for line in report.lines():
            print(line)
        results = f"--out {Path(args.out).name}_results"
        if report.script == "cycle.toml":
            print(f"next: excavator-pin plan --model {args.out} {results}")
        elif report.script:
            print(f"next: excavator-pin plan --model {args.out} --script {Path(args.out) / report.script} {results}")
        else:
            print(f"next: edit {Path(args.out) / 'cycle.toml'} (the draft does not load: see the warning), then plan")
    return 0


def add_commands(sub) -> None:
    """Add this module's subcommands to the ``excavator-pin`` parser."""
    info = sub.add_parser("info", help="summary of the machine model: masses, limits, workspace")
    info.add_argument("--model", default=None, help=MODEL_HELP)
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.add_argument(
        "--no-checks", action="store_true", help="skip the design checks (holding, transmission, toggle, forces)"
    )
    info.set_defaults(func=_info)

    bm = sub.add_parser("build-model", help="write a model folder from a brochure sheet (TOML, SI units)")
    bm.add_argument("sheet", help="the sheet (see docs/sheet-format.md)")
    bm.add_argument("--out", required=True, help="model folder to write (URDF, loops.toml, machine.toml, README)")
    bm.add_argument(
        "--force",
        action="store_true",
        help="write the closest model even if the sheet's figures cannot all be met, and replace a model of "
        "another machine in --out",
    )
    bm.add_argument("--json", action="store_true", help="print the build report as JSON")
    bm.set_defaults(func=_build_model)

    im = sub.add_parser("import", help="write a model folder from your MJCF or cut-open URDF and a role map")
    im.add_argument("source", help="MJCF (.xml, loops as <connect> equalities) or URDF (.urdf) file")
    im.add_argument("--map", required=True, help="role map roles.toml (see docs/import-format.md)")
    im.add_argument("--out", required=True, help="model folder to write (replaced as a whole)")
    im.add_argument("--force", action="store_true", help="write the model despite checks that failed")
    im.add_argument("--json", action="store_true", help="print the import report as JSON")
    im.set_defaults(func=_import)

    ds = sub.add_parser("draft-script", help="write a truck-loading motion script for any model")
    ds.add_argument("--model", default=None, help=MODEL_HELP)
    ds.add_argument("--out", default=None, help="output TOML file (default: print it)")
    ds.set_defaults(func=_draft_script, out_kind="file")
