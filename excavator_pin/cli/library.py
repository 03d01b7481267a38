"""Commands of the motion library: library build, library fit, library query."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..errors import ExcavatorPinError
from ._common import PLAN_FILES, Interrupted, _outside_libraries, _version, _warn

#: what a query folder holds besides a plan's files
QUERY_FILES = (*PLAN_FILES, "script.toml", "soil.json", "terrain.*")
#: worker counts the build's cost estimate is printed for
COST_WORKERS = (2, 16, 64, 256)
#: the fewest successful plans timed in a run that a 10,000-plan cost projection is made from
MIN_COST_PLANS = 3


def _hms(s: float) -> str:
    s = max(0.0, float(s))
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


class _Progress:
    """done / failed / remaining and the expected time left, on stderr (a bar on a terminal, else lines)."""

    def __init__(self) -> None:
        self.bar = None
        self.t0 = time.perf_counter()
        self.start_done = None
        self.last = 0.0
        self.counts: dict = {}  # the last counts reported (done, failed, remaining, total)

    def __call__(self, c: dict) -> None:
        self.counts = dict(c)
        if self.start_done is None:
            self.start_done = c["done"]
            if sys.stderr.isatty():
                from tqdm import tqdm

                self.bar = tqdm(total=c["total"], initial=c["done"], desc="library", unit="plan", file=sys.stderr)
        new = c["done"] - self.start_done
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / new * c["remaining"] if new else float("nan")
        text = f"{c['done']}/{c['total']} done, {c['failed']} failed, {c['remaining']} remaining"
        if self.bar is not None:
            self.bar.n = c["done"]
            self.bar.set_postfix_str(f"failed {c['failed']}, remaining {c['remaining']}")
            self.bar.refresh()
        elif new == 0 or c["remaining"] == 0 or time.perf_counter() - self.last > 10.0:
            self.last = time.perf_counter()
            left = f", about {_hms(eta)} left" if new and c["remaining"] else ""
            print(f"excavator-pin: library: {text}{left}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _build(args: argparse.Namespace) -> int:
    from ..library import MotionLibrary
    from ..librarybuild import build_library, read_index
    from ..libraryspec import load_spec

    spec = load_spec(args.spec)
    if args.scheduler and args.workers is not None:
        _warn(f"--workers {args.workers} is ignored with --scheduler: the scheduler's workers plan")
    bar = _Progress()
    try:
        rep = build_library(
            spec,
            args.out,
            workers=args.workers if args.workers is not None else 2,
            scheduler=args.scheduler,
            retry_failed=args.retry_failed,
            progress=bar,
        )
    except Interrupted as exc:
        bar.close()
        rest = "plan the rest"
        if Path(args.out, "library.json").is_file():
            entries, _ = read_index(args.out)
            stored = f"every plan finished so far is stored in {args.out} ({len(entries)} in its index)"
            if bar.counts.get("total") and bar.counts.get("remaining") == 0:  # (while the cluster closed)
                stored = f"every task is planned and stored in {args.out} ({len(entries)} in its index)"
                rest = "fit it" if not args.no_fit else "finish it"
        else:
            stored = f"before {args.out} was made"
        print(
            f"excavator-pin: library build interrupted: {stored}; run the same command again to {rest}",
            file=sys.stderr,
        )
        return 128 + exc.signum
    bar.close()
    d = rep.to_dict()
    print(
        f"library {args.out}: {rep.total} tasks; {rep.skipped} already done, {rep.planned} planned now "
        f"({rep.failed} failed)"
        + (f", {rep.recovered} recovered from their folders" if rep.recovered else "")
        + (f"; {rep.missing} planned again: the index had them, their folders were gone" if rep.missing else "")
    )
    if rep.planned:
        timed = len(rep.task_wall_s) or len(rep.warmup_wall_s)
        if not timed:
            how = "no per-plan time or cost projection: no plan of this run succeeded"
        elif rep.task_wall_s:
            how = (
                f"per successful plan {d['mean_plan_wall_s']:.2f} s wall, {d['mean_plan_cpu_s']:.2f} s CPU on its "
                "worker (each worker's first plan, its warm-up, left out)"
            )
        else:
            how = (
                f"per successful plan {d['mean_plan_wall_s']:.2f} s wall, {d['mean_plan_cpu_s']:.2f} s CPU on its "
                "worker (warm-up plans only: they include imports and kernel loading, an upper bound)"
            )
        print(
            f"  {rep.planned} plans in {rep.wall_s:.1f} s wall on {rep.workers} worker(s): "
            f"{rep.throughput:.3f} successful plans/s/worker; {how}"
        )
        if timed >= MIN_COST_PLANS:
            cost = ", ".join(f"{w} workers {_hms(rep.cost(10_000, w))}" for w in COST_WORKERS)
            cpu = ", ".join(f"{w} {_hms(rep.cost(10_000, w, cpu=True))}" for w in COST_WORKERS)
            mix = " (this spec's mix of modes)" if len(spec.modes) > 1 else ""
            print(
                f"  a 10,000-plan library at this per-plan wall time{mix}: {cost}; at its CPU time (a core per "
                f"worker): {cpu} (from {timed} successful plans)"
            )
        elif timed:
            print(
                f"  no 10,000-plan cost projection: {timed} successful plan{'s' if timed > 1 else ''} timed in this "
                f"run (at least {MIN_COST_PLANS} needed)"
            )
    per_mode = _per_mode_cpu(args.out)
    if len(per_mode) > 1:
        print(
            "  per mode (the library's successful plans, mean CPU on their worker, warm-ups included): "
            + ", ".join(f"{m} {cpu:.2f} s ({n} plan{'s' if n > 1 else ''})" for m, (cpu, n) in per_mode.items())
        )
    if rep.failed:
        _warn(
            f"{rep.failed} plan{'s' if rep.failed != 1 else ''} failed (recorded with their messages in "
            f"{args.out}/index.jsonl; --retry-failed plans them again)"
        )
        for what, msg in rep.failures[:3]:
            print(f"  failed {what}: {' '.join(str(msg).split())[:300]}", file=sys.stderr)
    entries, _ = read_index(args.out)
    ok = sum(1 for e in entries.values() if e["success"])
    if not ok:
        print(
            f"excavator-pin: FAILED: no plan of {args.out} succeeded ({len(entries)} failed; their messages are in "
            f"{args.out}/index.jsonl); nothing to fit",
            file=sys.stderr,
        )
        return 1
    if not args.no_fit:
        lib = MotionLibrary.load(args.out)
        try:
            summary = lib.fit()
        except ExcavatorPinError as exc:
            print(f"excavator-pin: FAILED: not fitted: {exc}", file=sys.stderr)
            return 1
        except Interrupted as exc:  # (it said "nothing was written": every plan is stored)
            print(
                f"excavator-pin: library build interrupted while fitting: every plan is stored in {args.out}; "
                f"fit it with: excavator-pin library fit {args.out}",
                file=sys.stderr,
            )
            return 128 + exc.signum
        _print_fit(summary)
    return 0


def _per_mode_cpu(libdir) -> dict:
    """mode -> (mean CPU s, count) over the successful plans of a library's index that record their CPU."""
    from ..librarybuild import read_index

    acc: dict = {}
    for e in read_index(libdir)[0].values():
        if e.get("success") and isinstance(e.get("cpu_s"), (int, float)):
            tot, n = acc.get(e["mode"], (0.0, 0))
            acc[e["mode"]] = (tot + float(e["cpu_s"]), n + 1)
    return {m: (tot / n, n) for m, (tot, n) in acc.items()}


def _print_fit(summary: dict) -> None:
    for g in summary["groups"]:
        comps = ", ".join(f"{n} {k}" for n, k in g["components"].items())
        plans = f"{g['plans']} plan{'s' if g['plans'] != 1 else ''}"
        print(
            f"  fitted {g['mode']} / {g['soil']}: {plans} over {', '.join(g['axes']) or 'no parameter'}; "
            f"PCA components per phase: {comps}"
        )
        if not g["axes"]:
            _warn(
                f"the {g['mode']} / {g['soil']} fit has no varying parameter ({plans}): a query can only return "
                "that plan, at its own values (--extrapolate generates from it without any trend)"
            )
        for n, e in g["leave_one_out"].items():
            print(
                f"    {n}: leave-one-out duration error mean {e['tf_mean_abs_s'] * 1e3:.1f} ms, max "
                f"{e['tf_max_abs_s'] * 1e3:.1f} ms"
            )


def _fit(args: argparse.Namespace) -> int:
    from ..library import MotionLibrary

    summary = MotionLibrary.load(args.libdir).fit()
    _print_fit(summary)
    print(f"wrote {args.libdir}/fit/fit.json")
    return 0


def _query(args: argparse.Namespace) -> int:
    from ..library import MotionLibrary
    from ..libraryindex import LibraryError
    from ..libraryranges import check_query_units
    from ..libraryspec import cold_plan_command
    from ..outputs import StagedFolder
    from .planning import _failed_target, _holds_success, _print_cycle

    out = Path(args.out)
    _outside_libraries(out, "the query", LibraryError)
    with StagedFolder(out, known=QUERY_FILES, marker=f"excavator-pin {_version()} library query") as stage:
        args.stage = stage
        lib = MotionLibrary.load(args.libdir)
        stale = _unfitted(lib)
        if stale:  # (a query used to generate from the old fit without a word)
            groups = ", ".join(f"{m} / {s}: {a} of {b}" for (m, s), (a, b) in sorted(stale.items()))
            _warn(
                f"{args.libdir}: its fit holds fewer successful plans than its index ({groups}); the query "
                f"generates from the fit as stored (refit: excavator-pin library fit {args.libdir})"
            )
        asked = {"dig_x": args.dig_x, "dig_depth": args.dig_depth, "truck_swing": args.truck_swing}
        asked["truck_distance"] = args.truck_distance
        try:
            check_query_units(lib.model, asked)  # mm or degrees: said before the library's hull is consulted
        except ExcavatorPinError as exc:
            option = str(exc).split(" ", 1)[0]
            raise type(exc)(f"--{option.replace('_', '-')}: {exc}") from None
        soil = _check_given(lib, asked, args.mode, args.soil)
        result = lib.query(
            dig_x=args.dig_x,
            dig_depth=args.dig_depth,
            truck_swing=args.truck_swing,
            truck_distance=args.truck_distance,
            soil=soil,
            mode=args.mode,
            polish=args.polish,
            extrapolate=args.extrapolate,
            retime=args.retime,
            search=args.search,
            dense=args.dense,
        )
        rec = result.provenance["library"]
        if result.success and not result.energy:  # a generated (or retimed) motion: its energy, as a plan's
            from ..energy import cycle_energy

            result.energy = cycle_energy(lib.model, result).to_dict()
        _print_cycle(result, lib.model.name, lib.model)
        how = f"polished in {rec['polish_time_s']:.2f} s; " if rec["polished"] else ""
        print(
            f"  {how}generated in {rec['query_time_s'] * 1e3:.1f} ms{_checked(rec)} (the first query of a process "
            "includes loading the dynamics kernels)"
        )
        if rec.get("extrapolated"):
            print(
                "  extrapolated: the task lies outside the library's successful plans (--extrapolate); the "
                "generator's figures there are not backed by plans"
            )
        for ph in rec.get("solved") or []:
            print(f"  {ph['phase']}: {ph['solved'].replace('asked for (search=True)', 'asked for by --search')}")
        if rec.get("retimed"):
            print(f"  {_retimed(rec)}")
        written = lib.save(result, stage.path)
        if not args.no_figures:
            from ..report import plot_cycle

            written += [p.name for p in plot_cycle(lib.model, result, stage.path)]
        target = out
        if not result.success and not args.force and _holds_success(out):
            target = _failed_target(out)
        final = stage.commit(target)
    print(f"wrote {', '.join(f'{final}/{w}' for w in written)}")
    mode = args.mode or lib.manifest["modes"][0]
    cold = cold_plan_command(f"{final}/script.toml", mode, lib.model, out=f"{final}_cold")
    print(f"  the same task planned cold, to compare: {cold}")
    if not result.success:
        bad = [p for p in result.phases if not p.success]
        first = " ".join(bad[0].message.split())
        what = "the polished plan failed" if rec["polished"] else "the generated motion breaks a limit"
        hint = "" if rec["polished"] else "; --polish plans it from there"
        print(
            f"excavator-pin: error: {what} in {', '.join(p.phase for p in bad)} ({final} is marked FAILED{hint}): "
            f"{bad[0].phase}: {first}",
            file=sys.stderr,
        )
        return 1
    return 0


def _unfitted(lib) -> dict[tuple[str, str], tuple[int, int]]:
    """``(mode, soil) -> (plans its fit holds, successful plans in the index)`` of a :class:`MotionLibrary` where
    the index holds successful plans its stored fit does not (planned after the fit, e.g. a build resumed with
    --no-fit); {} when the fit is up to date or there is none."""
    if not lib.fits:
        return {}
    held: dict[tuple[str, str], set] = {}
    for e in lib.entries.values():
        if e["success"] and e.get("phases"):
            held.setdefault((e["mode"], e["params"]["soil"]), set()).add(e["key"])
    out = {}
    for key, keys in held.items():
        fitted = set(lib.fits[key].keys) if key in lib.fits else set()
        if keys - fitted:
            out[key] = (len(fitted & keys), len(keys))
    return out


def _checked(rec: dict) -> str:
    """How the generated motion of a query's record (``provenance["library"]``) was re-checked, for its line."""
    if rec.get("recheck_samples") is None:  # a polish without --retime or --dense
        return ", not re-checked: the polish verifies its own result"
    samples = sorted(set(rec["recheck_samples"].values()))
    if len(samples) == 1:
        check = f"the {samples[0]}-sample re-check"
    else:
        check = "the re-check on " + ", ".join(f"{n} {m}" for n, m in rec["recheck_samples"].items()) + " samples"
    return f" with {check}{' (--dense)' if rec.get('dense') else ''}"


def _retimed(rec: dict) -> str:
    """The line of a query's record that says which generated phases --retime slowed down (and whether the
    polish started from them: a min-time polish starts from the min-time-direct plans' motion instead)."""
    factors = ", ".join(f"{n} x{k:.4f}" for n, k in rec["retimed"].items())
    if not rec.get("polished"):
        return f"slowed down to hold every limit: {factors}"
    if rec.get("start_mode", rec.get("asked_mode")) != rec.get("asked_mode"):
        return (
            f"the generated {rec['asked_mode']} motion was slowed down ({factors}), but the polish started from "
            f"the library's {rec['start_mode']} motion, as generated (--retime changed nothing it returns)"
        )
    return f"the generated motion the polish started from was slowed down: {factors}"


def _check_given(lib, asked: dict, mode: str | None, soil: str | None) -> str | None:
    """Every parameter the library varies must be given: all the missing ones are named, as options. Returns
    the soil to query: ``soil``, or the library's soil file of that name (``--soil my_soil.json`` from any
    folder, the file's name being unique among the library's soils)."""
    from ..libraryindex import LibraryError
    from ..libraryranges import successful_values
    from ..soil import PRESETS

    if not lib.fits:
        from ..librarybuild import read_index

        entries = read_index(lib.folder)[0].values()
        if not any(e["success"] for e in entries):
            raise LibraryError(
                f"{lib.folder}: no plan of the library succeeded ({len(entries)} failed; their messages are in "
                f"{lib.folder}/index.jsonl): nothing to generate from"
            )
        raise LibraryError(f"{lib.folder}: not fitted yet (run: excavator-pin library fit {lib.folder})")
    grid = lib.manifest["grid"]
    mode = mode or lib.manifest["modes"][0]
    if mode not in lib.manifest["modes"]:  # (before the missing values: their spans are per mode)
        raise LibraryError(f"--mode {mode}: the library {lib.folder} holds {', '.join(lib.manifest['modes'])}")
    missing = [k for k, v in asked.items() if v is None and len(grid.get(k, ())) > 1]
    names = [s if s in PRESETS else Path(s).name for s in grid["soil"]]
    spans = [successful_values(lib.fits, mode, k, grid) for k in missing]
    if soil is None and len(grid["soil"]) > 1:
        missing.append("soil")
        spans.append(f"its soils: {', '.join(names)}")
    if missing:
        options = [f"--{k.replace('_', '-')}" for k in missing]
        common = f"the library's successful {mode} plans span "
        if sum(t.startswith(common) for t in spans) > 1:
            first = next(i for i, t in enumerate(spans) if t.startswith(common))
            joined = common + "; ".join(t.removeprefix(common) for t in spans if t.startswith(common))
            spans = [joined if i == first else t for i, t in enumerate(spans) if i == first or not t.startswith(common)]
        raise LibraryError(f"{lib.folder} varies {', '.join(missing)}: give {', '.join(options)} ({'; '.join(spans)})")
    if soil is not None and soil not in PRESETS and not Path(soil).is_file() and names.count(Path(soil).name) == 1:
        return grid["soil"][names.index(Path(soil).name)]
    return soil


def add_commands(sub) -> None:
    """Add the ``library`` command group to the ``excavator-pin`` parser."""
    lib = sub.add_parser("library", help="a motion library: plan a grid of tasks on a Dask cluster, query it in ms")
    lsub = lib.add_subparsers(
        dest="library_command", required=True, metavar="SUBCOMMAND", help="build, fit or query a motion library"
    )

    b = lsub.add_parser("build", help="plan every task of SPEC.toml (resumes: plans only what LIBDIR lacks)")
    b.add_argument("spec", help="library spec TOML (script, model, modes, [grid]; see the README)")
    b.add_argument("--out", required=True, help="library folder LIBDIR (created; an existing library is resumed)")
    b.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes of the local Dask cluster (default 2; not with --scheduler)",
    )
    b.add_argument("--scheduler", default=None, help="address of a running Dask scheduler, e.g. tcp://host:8786")
    b.add_argument("--retry-failed", action="store_true", help="plan the tasks whose plans failed again")
    b.add_argument("--no-fit", action="store_true", help="do not fit the generator at the end")
    b.set_defaults(func=_build, out_kind=None)

    f = lsub.add_parser("fit", help="fit the generator (PCA + RBF per phase) of a built library")
    f.add_argument("libdir", help="library folder")
    f.set_defaults(func=_fit, out_kind=None)

    q = lsub.add_parser("query", help="a cycle for one task from the library (ms), or polished by the planner")
    q.add_argument("libdir", help="library folder")
    q.add_argument("--dig-x", type=float, default=None, help="m, tip x of the dig start")
    q.add_argument("--dig-depth", type=float, default=None, help="m, the dig's grade (max depth below the surface)")
    q.add_argument("--truck-swing", type=float, default=None, help="rad, truck direction")
    q.add_argument("--truck-distance", type=float, default=None, help="m, swing axis to truck box centre")
    q.add_argument("--soil", default=None, help="soil preset or file of the library (default: its only soil)")
    q.add_argument(
        "--mode",
        default=None,
        choices=["min-time", "min-torque", "min-time-direct"],
        help="the library's mode to generate (default: the first of its modes by name: min-time, "
        "min-time-direct, min-torque)",
    )
    q.add_argument(
        "--polish",
        action="store_true",
        help="warm-start the planner from the generated motion on the nearest plans' grid (min-time: the direct "
        "formulation's result, labelled so, unless a shorter duration looks feasible)",
    )
    q.add_argument(
        "--search",
        action="store_true",
        help="with --polish and min-time: always run min-time's line search below the polished duration (slower)",
    )
    q.add_argument(
        "--retime",
        action="store_true",
        help="slow a generated phase that breaks a limit down until every limit holds (at most 25 %%)",
    )
    q.add_argument(
        "--dense",
        action="store_true",
        help="re-check the generated motion on the planner's re-check grid of its nearest plans' finest grid "
        "(301 or 601 samples where the planner refined them) instead of the base 151 (slower)",
    )
    q.add_argument("--extrapolate", action="store_true", help="generate outside the hull of the library's plans")
    q.add_argument("--out", required=True, help="output folder (replaced as a whole at the end)")
    q.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    q.add_argument("--force", action="store_true", help="replace a successful result in --out with a failed one")
    q.set_defaults(func=_query, out_kind="folder")
