"""Commands on saved results: export-html, view, report."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from ..errors import ExcavatorPinError
from ._common import (
    _warn,
)


def _load_result(args: argparse.Namespace):
    """The saved result and the model it was planned with (or ``--model``, checked against the record)."""
    from ..cycle import CycleResult
    from ..model import load_model
    from ..provenance import check_model, recorded_model

    result = CycleResult.load(args.result_dir)
    if args.model is not None:
        model = load_model(args.model)
        for w in check_model(model, result.provenance):
            _warn(w)
        return result, model
    model = recorded_model(result.provenance, str(args.result_dir))
    if model is None:
        _warn(f"{args.result_dir}: the result records no model (older version); using the shipped default model")
        model = load_model(None)
    return result, model


def _operator_qa(model, log_path, map_path=None):
    """The operator's actuated coordinates from ``--log`` (read through ``--map`` if given), or None."""
    if log_path is None:
        if map_path is not None:
            raise ExcavatorPinError("--map: a column map needs a log; give --log too")
        return None
    from ..logs import read_log

    return read_log(log_path, model, columns=map_path).qa


def _export_html(args: argparse.Namespace) -> int:
    from ..viz import export_html

    result, model = _load_result(args)
    out = args.out or f"{args.result_dir}/cycle.html"
    export_html(model, result, out, operator_qa=_operator_qa(model, args.log, args.map))
    print(f"wrote {out}" + ("" if result.success else f" (a FAILED plan: {result.failure})"))
    if not result.success:
        _warn(f"{args.result_dir} is a FAILED plan, not a valid trajectory (the page says so in red)")
    return 0


def _view(args: argparse.Namespace) -> int:
    from ..viz import view

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ExcavatorPinError(f"--duration: expected a positive number of seconds, got {args.duration}")
    _check_host(args.host)
    result, model = _load_result(args)
    op = _operator_qa(model, args.log, args.map)
    if not result.success:
        _warn(f"this is a FAILED plan, not a valid trajectory: {result.failure}")

    def show(url):
        print(f"meshcat viewer: {url}  (Ctrl-C to stop)", flush=True)

    view(model, result, operator_qa=op, duration=args.duration, on_url=show, host=args.host)
    print("viewer stopped")
    return 0


def _check_host(host: str) -> None:
    """The viewer's --host must be an address this machine can listen on."""
    import socket

    try:
        infos = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM)
        family, _, _, _, addr = infos[0]
        with socket.socket(family, socket.SOCK_STREAM) as sock:
            sock.bind(addr)
    except (OSError, UnicodeError) as exc:
        why = getattr(exc, "strerror", None) or str(exc)
        raise ExcavatorPinError(
            f"--host {host}: cannot listen on it ({why}); give an address of this machine, e.g. 127.0.0.1 "
            "(this machine only) or 0.0.0.0 (every interface)"
        ) from None


def _report(args: argparse.Namespace) -> int:
    import os
    import tempfile

    from ..outputs import PID_FILE, remove_stale_partials, signals_blocked
    from ..report import plot_cycle

    result, model = _load_result(args)
    out = Path(args.out or args.result_dir)
    if out.exists() and not out.is_dir():
        raise ExcavatorPinError(f"--out {out}: exists and is not a folder (report writes figures into a folder)")
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_partials(out / "report")  # a killed report's .report.partial-* (its process gone)
    stage = Path(tempfile.mkdtemp(prefix=".report.partial-", dir=out))
    (stage / PID_FILE).write_text(f"{os.getpid()}\n")
    try:
        names = [p.name for p in plot_cycle(model, result, stage)]
        if args.html:
            from ..viz import export_html

            export_html(model, result, stage / "cycle.html")
            names.append("cycle.html")
        with signals_blocked():  # the new set of figures as a whole
            for n in names:
                os.replace(stage / n, out / n)
    finally:
        import shutil

        shutil.rmtree(stage, ignore_errors=True)
    print(f"wrote {', '.join(f'{out}/{n}' for n in names)}" + ("" if result.success else " (a FAILED plan)"))
    if not result.success:
        _warn(f"{args.result_dir} is a FAILED plan, not a valid trajectory (every figure says so in red)")
    return 0


LOG_MAP_HELP = "column map (TOML) for a --log not in our CSV format (see log-convert)"


def add_commands(sub) -> None:
    """Add this module's subcommands to the ``excavator-pin`` parser."""
    result_model = "model to draw with (default: the one the result was planned with, checked by its hash)"
    exp = sub.add_parser("export-html", help="standalone animated HTML of a planned cycle")
    exp.add_argument("result_dir", help="a result folder written by 'excavator-pin plan'")
    exp.add_argument("--out", default=None, help="output HTML file (default RESULT_DIR/cycle.html)")
    exp.add_argument("--log", default=None, help="operator field log: draw its tip path in blue")
    exp.add_argument("--map", default=None, help=LOG_MAP_HELP)
    exp.add_argument("--model", default=None, help=result_model)
    exp.set_defaults(func=_export_html, out_kind="file")

    vw = sub.add_parser("view", help="live meshcat viewer playing a planned cycle in a loop")
    vw.add_argument("result_dir", help="a result folder written by 'excavator-pin plan'")
    vw.add_argument("--log", default=None, help="operator field log: draw its tip path in blue")
    vw.add_argument("--map", default=None, help=LOG_MAP_HELP)
    vw.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)")
    vw.add_argument(
        "--host",
        default="127.0.0.1",
        help="address the viewer's server binds (default 127.0.0.1, this machine only; 0.0.0.0 for every interface)",
    )
    vw.add_argument("--model", default=None, help=result_model)
    vw.set_defaults(func=_view)

    rep = sub.add_parser("report", help="redraw the figures of a saved result (with the model it was planned with)")
    rep.add_argument("result_dir", help="a result folder written by 'excavator-pin plan'")
    rep.add_argument("--out", default=None, help="folder for the figures (default RESULT_DIR)")
    rep.add_argument("--html", action="store_true", help="also write cycle.html")
    rep.add_argument("--model", default=None, help=result_model)
    rep.set_defaults(func=_report)
