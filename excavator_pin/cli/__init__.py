"""The ``excavator-pin`` command line. Units printed are SI (kg, m, Pa, W, N m).

Exit status: 0 success; 1 the work ran but failed (a failed plan, a failed
comparison); 2 bad input or an unusable path (one line on stderr, no
traceback); 130 / 143 interrupted by SIGINT / SIGTERM (one line on stderr).

Outputs are never half-written: an output folder is built in a temporary
sibling folder and swapped into place at the end (see
:mod:`excavator_pin.outputs`), files are written under a temporary name and
renamed, so an interrupted or failed command leaves the complete old output
or the complete new one. Servers and child processes end with the command.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
from pathlib import Path

from ..errors import ExcavatorPinError
from . import fieldlog, hydraulic, library, machine, planning, results
from ._common import INPUT_OPTIONS, Interrupted, _on_signal, _version

__all__ = ["build_parser", "main"]

#: the command modules, in the order their commands are listed in --help
COMMAND_MODULES = (machine, fieldlog, planning, results, library, hydraulic)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``excavator-pin`` (every option has a help text)."""
    p = argparse.ArgumentParser(
        prog="excavator-pin",
        description="Dynamically optimal excavator motions (SI units throughout).",
        epilog="exit status: 0 ok, 1 the work failed (e.g. a failed plan), 2 bad input, 130/143 interrupted",
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}", help="print the version and exit")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress to stderr")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMAND_MODULES:
        module.add_commands(sub)
    return p


class _LogFormat(logging.Formatter):
    """``excavator-pin: warning: ...`` (the library's warnings read like the CLI's own)."""

    def format(self, record: logging.LogRecord) -> str:
        return f"excavator-pin: {record.levelname.lower()}: {record.getMessage()}"


class _StderrHandler(logging.StreamHandler):
    """A handler writing to whatever ``sys.stderr`` is at each record (so it follows redirections)."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


def _setup_logging(verbose: bool) -> None:
    root = logging.getLogger()
    if not any(isinstance(h, _StderrHandler) for h in root.handlers):
        handler = _StderrHandler()
        handler.setFormatter(_LogFormat())
        root.addHandler(handler)
    root.setLevel(logging.INFO if verbose else logging.WARNING)


def _same_path(out: Path, given: Path, folder: bool) -> bool:
    """``out`` is the input ``given`` (or, for an output folder, holds it)."""
    try:
        o, g = out.resolve(), given.resolve()
    except (OSError, RuntimeError):
        return False
    if o == g:
        return True
    return folder and g.exists() and o in g.parents


def _foreign_file(path: Path, command: str) -> str:
    """What an existing ``path`` should have been for ``command`` to overwrite it ("" when it may)."""
    if not path.is_file() or path.stat().st_size == 0:
        return ""
    try:
        head = path.read_bytes()[:4096].decode("utf-8", "replace")
    except OSError:
        return ""
    if command in ("simulate-log", "log-convert"):
        from ..logs import HEADER

        return "" if head.startswith(HEADER) else "a field log"
    if command == "estimate-soil":
        try:
            ok = isinstance(json.loads(path.read_text()), dict) and "delta" in head
        except (OSError, ValueError):
            ok = False
        return "" if ok else "a soil file"
    if command == "export-html":
        return "" if head.lstrip().lower().startswith("<!doctype html") else "an HTML page"
    return ""


def _check_out(args: argparse.Namespace) -> None:
    out = getattr(args, "out", None)
    kind = getattr(args, "out_kind", None)
    if out is not None and not out.strip() and (kind is not None or args.command == "report"):
        raise ExcavatorPinError("--out: empty; give a file or folder name")
    if not out or kind is None:
        return
    path = Path(out)
    for attr, option in INPUT_OPTIONS.items():
        given = getattr(args, attr, None)
        if given and _same_path(path, Path(given), folder=kind == "folder"):
            raise ExcavatorPinError(
                f"--out {out}: is also the input {option}; it would be overwritten: choose another "
                + ("folder" if kind == "folder" else "file name")
            )
    if kind == "folder" and path.exists() and not path.is_dir():
        raise ExcavatorPinError(f"--out {out}: exists and is not a folder")
    if kind == "file":
        if path.is_dir():
            raise ExcavatorPinError(f"--out {out}: is a folder, expected a file name")
        if not path.absolute().parent.is_dir():
            raise ExcavatorPinError(f"--out {out}: the folder {path.absolute().parent} does not exist")
        what = _foreign_file(path, args.command)
        if what:
            raise ExcavatorPinError(
                f"--out {out}: exists and is not {what} written by excavator-pin; it would be overwritten: choose "
                "another file name (or delete it first)"
            )


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (see the module docstring)."""
    from ._common import PipeSafe

    streams = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = PipeSafe(streams[0]), PipeSafe(streams[1])  # a closed pipe stops no command
    try:
        return _main(argv)
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        sys.stdout, sys.stderr = streams


def _main(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    _setup_logging(args.verbose)
    handlers = {}
    try:
        for s in (signal.SIGINT, signal.SIGTERM):
            handlers[s] = signal.signal(s, _on_signal)
    except ValueError:  # not the main thread: leave the signals alone
        pass
    try:
        _check_out(args)
        return int(args.func(args))
    except Interrupted as exc:
        name = signal.Signals(exc.signum).name
        stage = getattr(args, "stage", None)
        done = stage.committed if stage is not None else None
        out = getattr(args, "out", None)
        if args.command == "view":
            what = "the viewer and its server are stopped"
        elif done:
            what = f"after writing {done}"
        elif out and getattr(args, "out_kind", None):
            what = f"{out} is unchanged"
        else:
            what = "nothing was written"
        print(f"excavator-pin: interrupted by {name}; {what}", file=sys.stderr)
        return 128 + exc.signum
    except ExcavatorPinError as exc:
        print(f"excavator-pin: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"excavator-pin: error: {exc}", file=sys.stderr)
        return 2
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
