"""Shared pieces of the command line (:mod:`excavator_pin.cli._common`): output into a closed pipe.

``excavator-pin ... | head`` closes the pipe early: the command must end with its own exit status, print no
"[Errno 32] Broken pipe" and, for a library build, plan everything (its progress going nowhere is no reason to
stop). The pipes here are closed before the command starts, so the write fails every time (no race with a
reader).
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys

from excavator_pin.cli._common import PipeSafe


def _closed_pipe() -> int:
    r, w = os.pipe()
    os.close(r)
    return w


def _run(args: list[str], *, stderr_closed: bool = False, timeout: float = 300) -> subprocess.CompletedProcess:
    w = _closed_pipe()
    try:
        return subprocess.run(
            [sys.executable, "-m", "excavator_pin", *args],
            stdout=w,
            stderr=w if stderr_closed else subprocess.PIPE,
            text=True,
            timeout=timeout,
        )
    finally:
        os.close(w)


class _Broken(io.StringIO):
    def write(self, text):
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self):
        raise BrokenPipeError(32, "Broken pipe")


def test_pipe_safe_stream_goes_quiet():
    s = PipeSafe(_Broken())
    assert s.write("x" * 10) == 10 and s.gone
    s.write("more")
    s.flush()  # nothing raised once gone
    ok = PipeSafe(io.StringIO())
    ok.write("abc")
    assert ok.getvalue() == "abc" and not ok.gone


def test_stdout_closed_exits_with_the_commands_status():
    p = _run(["stroke-times", "--json"])
    assert p.returncode == 0 and p.stderr == "", p.stderr
    p = _run(["plan", "--help"])
    assert p.returncode == 0 and p.stderr == "", p.stderr
    p = _run(["stroke-times", "--table1", "--mode", "heavy"])  # a bad input keeps its own status
    assert p.returncode == 2 and "error: --mode heavy with --table1" in p.stderr and "Errno" not in p.stderr


def test_library_build_into_closed_pipes_plans_everything(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('modes = ["min-time-direct"]\n[grid]\ndig_x = [7.3, 7.6]\n')
    lib = tmp_path / "lib"
    p = _run(["library", "build", str(spec), "--out", str(lib), "--workers", "1"], stderr_closed=True, timeout=600)
    assert p.returncode == 0
    lines = (lib / "index.jsonl").read_text().splitlines()
    assert len(lines) == 2 and all(json.loads(x)["success"] for x in lines)
    assert (lib / "fit" / "fit.json").is_file()
