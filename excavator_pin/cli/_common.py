"""Shared pieces of the command line: signals, warnings, option checks, output kinds."""

from __future__ import annotations

import signal
import sys

from ..errors import ExcavatorPinError

MODEL_HELP = (
    "model folder or machine.toml, or a shipped model by name: excavator_30t (the default), excavator_20t, excavator_8t"
)
#: what each folder-writing command leaves in --out (an older output without marker may hold only these)
PLAN_FILES = ("result.json", "trajectory.csv", "result.npz", "*.png", "cycle.html")
COMPARE_FILES = ("*_force.png", "force_errors.json")
OPERATOR_FILES = ("comparison.json", "comparison.md", "min_torque", "min_time")
#: simulate-log writes at most this many cycles (about 25 s of log each)
MAX_CYCLES = 1000
#: estimate-soil runs at most this many local searches (about a second each)
MAX_STARTS = 200
#: the inputs an --out may not overwrite: attribute -> option name
INPUT_OPTIONS = {
    "log": "--log",
    "map": "--map",
    "soil": "--soil",
    "initial": "--initial",
    "script": "--script",
    "model": "--model",
    "result_dir": "RESULT_DIR",
}


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived (a BaseException, so that no ``except Exception`` swallows it)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


class PipeSafe:
    """A text stream that stops writing, quietly, once its reader has gone (EPIPE: ``... | head``).

    The command goes on (a plan or a library build is not stopped because nobody reads its progress) and ends
    with its own exit status; the stream's file descriptor is pointed at ``os.devnull`` so that nothing
    (not the interpreter's last flush either) reports "[Errno 32] Broken pipe".
    """

    def __init__(self, stream) -> None:
        self._stream = stream
        self.gone = False

    def write(self, text: str) -> int:
        if not self.gone:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._lost()
        return len(text)

    def flush(self) -> None:
        if not self.gone:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._lost()

    def _lost(self) -> None:
        import os

        self.gone = True
        try:
            fd = self._stream.fileno()
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, fd)
            os.close(null)
        except (OSError, ValueError, AttributeError):  # no descriptor (e.g. a StringIO): nothing to redirect
            pass

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


def _on_signal(signum, frame) -> None:
    # later signals during the clean-up are ignored: the command is already ending
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)
    raise Interrupted(signum)


def _warn(text: str) -> None:
    print(f"excavator-pin: warning: {text}", file=sys.stderr)


def _check_seed(seed: int) -> None:
    if seed < 0:
        raise ExcavatorPinError(f"--seed: expected a whole number >= 0, got {seed}")


def _soil_option(option: str, value: str) -> None:
    """Load a --soil / --initial value once, so that its error names the option."""
    from ..soil import load_soil

    try:
        load_soil(value)
    except ExcavatorPinError as exc:
        text = str(exc)
        raise ExcavatorPinError(f"{option} {text}" if text.startswith(value) else f"{option}: {text}") from None


def _outside_libraries(out, what: str, error=ExcavatorPinError) -> None:
    """Refuse an ``--out`` that is a motion library or inside one (a folder holding ``library.json``): its
    plan, base and fit folders carry excavator-pin's marker, so they would be replaced without a word."""
    from pathlib import Path

    here = Path(out).resolve()
    held = next((d for d in (here, *here.parents) if (d / "library.json").is_file()), None)
    if held is not None:
        where = "is a motion library" if held == here else f"is inside the motion library {held}"
        raise error(f"--out {out}: {where}; write {what} to a folder of its own, outside any library")


def _version() -> str:
    from ..provenance import package_version

    return package_version()
