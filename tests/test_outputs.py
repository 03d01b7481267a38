"""Outputs: strict JSON, atomic files and staged folders that leave the old or the new, never a mix."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from excavator_pin import outputs
from excavator_pin.outputs import OutputError, StagedFolder, atomic_path, json_safe, staged_folder, write_json


def _strict_load(text: str):
    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def test_json_is_strict(tmp_path):
    data = {
        "a": math.nan,
        "b": [np.inf, -np.inf, 1.0],
        "c": np.float64(2.5),
        "d": np.arange(3),
        "e": {"f": float("inf")},
    }
    path = write_json(tmp_path / "x.json", data)
    back = _strict_load(path.read_text())
    assert back == {"a": None, "b": [None, None, 1.0], "c": 2.5, "d": [0, 1, 2], "e": {"f": None}}
    assert json_safe(np.bool_(True)) is True
    with pytest.raises(TypeError):
        json_safe(object())


def test_atomic_file_keeps_the_old_one_on_error(tmp_path):
    path = tmp_path / "f.txt"
    path.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash while writing")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.txt"]  # no temporary left
    with atomic_path(path) as tmp:
        tmp.write_text("new")
    assert path.read_text() == "new"
    assert oct(path.stat().st_mode & 0o777) != oct(0o600)  # not mkstemp's private mode


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two-renames"])
def test_staged_folder_swaps_old_for_new(tmp_path, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(outputs, "_renameat2_exchange", lambda: None)
    out = tmp_path / "res"
    with staged_folder(out) as stage:
        (stage / "a.txt").write_text("1")
    assert (out / "a.txt").read_text() == "1" and (out / outputs.MARKER).is_file()
    with staged_folder(out) as stage:
        assert (out / "a.txt").read_text() == "1"  # the old output is untouched while the new is built
        (stage / "b.txt").write_text("2")
    assert sorted(p.name for p in out.iterdir()) == sorted([outputs.MARKER, "b.txt"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]  # no staging or old folder left
    assert oct(out.stat().st_mode & 0o777) != oct(0o700)


def test_staged_folder_discarded_on_error(tmp_path):
    out = tmp_path / "res"
    with staged_folder(out) as stage:
        (stage / "a.txt").write_text("1")
    with pytest.raises(KeyboardInterrupt), staged_folder(out) as stage:
        (stage / "a.txt").write_text("half")
        raise KeyboardInterrupt
    assert (out / "a.txt").read_text() == "1"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_foreign_folders_are_never_replaced(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    (home / "thesis.tex").write_text("precious")
    with pytest.raises(OutputError, match=r"thesis\.tex.*choose a new or empty folder"):
        StagedFolder(home)
    old = tmp_path / "old_result"  # an output of an older version: no marker, only known names
    old.mkdir()
    (old / "result.json").write_text("{}")
    (old / "forces.png").write_bytes(b"png")
    with staged_folder(old, known=("result.json", "*.png")) as stage:
        (stage / "result.json").write_text("{}")
    assert (home / "thesis.tex").read_text() == "precious"
    f = tmp_path / "afile"
    f.write_text("x")
    with pytest.raises(OutputError, match="not a folder"):
        StagedFolder(f)


def test_commit_elsewhere(tmp_path):
    with StagedFolder(tmp_path / "res") as st:
        (st.path / "a.txt").write_text("1")
        got = st.commit(tmp_path / "res-failed")
    assert got == tmp_path / "res-failed" and st.committed == got
    assert not (tmp_path / "res").exists() and (got / "a.txt").is_file()


def test_stale_partials_of_a_killed_run_are_removed(tmp_path):
    """A SIGKILLed run's staging folder (its recorded process gone) is removed by the next StagedFolder of the
    same output; one of a live process, one of another output, a foreign look-alike and a recent one without
    a process id are kept. The committed folder carries no process-id file."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "k1"
    code = (
        "import sys, time; from excavator_pin.outputs import StagedFolder; "
        f"s = StagedFolder({str(out)!r}); (s.path / 'result.json').write_text('{{}}'); "
        "print(s.path, flush=True); time.sleep(60)"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    killed = Path(proc.stdout.readline().strip())
    assert killed.is_dir() and (killed / outputs.PID_FILE).read_text().strip() == str(proc.pid)
    # while it runs, its folder is in use: kept
    with StagedFolder(out) as st:
        assert killed.is_dir() and st.removed_stale == []
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    live = Path(tempfile.mkdtemp(prefix=".k1.partial-", dir=tmp_path))
    (live / outputs.PID_FILE).write_text(f"{os.getpid()}\n")
    other = Path(tempfile.mkdtemp(prefix=".k10.partial-", dir=tmp_path))  # another output's
    (other / outputs.PID_FILE).write_text("999999999\n")
    lookalike = tmp_path / ".k1.partial-notours-at-all"
    lookalike.mkdir()
    recent = Path(tempfile.mkdtemp(prefix=".k1.partial-", dir=tmp_path))  # an older version's, no pid file
    old = Path(tempfile.mkdtemp(prefix=".k1.partial-", dir=tmp_path))
    (old / "result.json").write_text("{}")
    day_ago = time.time() - 2 * outputs.STALE_AGE
    os.utime(old / "result.json", (day_ago, day_ago))
    os.utime(old, (day_ago, day_ago))
    with StagedFolder(out) as st:
        (st.path / "result.json").write_text("{}")
        assert sorted(st.removed_stale) == sorted([killed, old])
        st.commit()
    assert not killed.exists() and not old.exists()
    assert live.is_dir() and other.is_dir() and lookalike.is_dir() and recent.is_dir()
    assert not (out / outputs.PID_FILE).exists() and (out / outputs.MARKER).is_file()


def test_a_killed_reports_staging_folder_is_removed(tmp_path):
    """``report`` stages its figures in ``RESULT/.report.partial-*``: a dead process's one is swept, as
    ``cli/results.py`` does before staging (``remove_stale_partials(RESULT / "report")``)."""
    import subprocess
    import sys

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = Path(tempfile.mkdtemp(prefix=".report.partial-", dir=tmp_path))
    (stale / outputs.PID_FILE).write_text(dead.stdout)
    (stale / "cycle.png").write_bytes(b"x")
    keep = tmp_path / "cycle.png"
    keep.write_bytes(b"figure")
    assert outputs.remove_stale_partials(tmp_path / "report") == [stale]
    assert not stale.exists() and keep.read_bytes() == b"figure"
