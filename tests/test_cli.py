"""The command line: info (text and JSON) and one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

from excavator_pin.cli import main


def test_info_text(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "29,300 kg" in out and "max digging reach" in out
    # the hydraulic circuit the planner uses: its rows, modes, confluence, regeneration and flow sharing
    assert "planner rows: circuit; 2 pumps; work modes power 2,100 rpm" in out
    assert "regeneration boom_lower 0.20, arm_in 0.20; sharing priority (swing)" in out


def test_info_json(capsys):
    assert main(["info", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["total_mass_kg"] == 29300.0
    assert data["actuated_joints"][0] == "swing"
    assert 10.0 < data["workspace_m"]["reach"] < 11.0
    c = data["circuit"]
    assert c["planner_rows"] == "circuit" and c["sharing"] == "priority" and c["priority"] == [["swing"]]
    assert "arm_in" in c["confluence"] and c["regeneration"]["arm_in"] == pytest.approx(0.2)


def test_bad_model_is_one_line_error(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "excavator_pin", "info", "--model", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "no machine.toml in this folder" in proc.stderr


def test_soil_pipeline(tmp_path, capsys):
    log = tmp_path / "log.csv"
    soil = tmp_path / "soil.json"
    out = tmp_path / "cmp"
    assert main(["simulate-log", "--soil", "loam", "--cycles", "2", "--seed", "3", "--out", str(log)]) == 0
    assert main(["estimate-soil", "--log", str(log), "--out", str(soil), "--starts", "2"]) == 0
    data = json.loads(soil.read_text())
    for k in ("delta", "phi", "beta", "gamma", "c"):
        assert isinstance(data[k], float)
    assert main(["compare", "--log", str(log), "--soil", str(soil), "--out", str(out)]) == 0
    for name in ("boom", "arm", "bucket"):
        png = out / f"{name}_force.png"
        assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    errors = json.loads((out / "force_errors.json").read_text())
    assert errors["all"]["boom"]["relative_rms"] < 0.1
    assert len(errors["dig_cycles"]) == 2
    capsys.readouterr()


def test_bad_log_is_one_line_error(tmp_path):
    log = tmp_path / "bad.csv"
    log.write_text(
        "# units: time=s swing=rad stroke=mm pressure=bar\n"
        "time,swing,boom_stroke,arm_stroke,bucket_stroke,boom_head,boom_rod,arm_head,arm_rod,bucket_head,bucket_rod\n"
        "0.0,0,500,500,500,10,0,10,0,10,0\n"
        "0.1,0,500,abc,500,10,0,10,0,10,0\n"
    )
    proc = subprocess.run(
        [sys.executable, "-m", "excavator_pin", "estimate-soil", "--log", str(log), "--out", str(tmp_path / "s.json")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    line = proc.stderr.strip()
    assert "\n" not in line and str(log) in line and "line 4" in line and "'arm_stroke'" in line


def test_plan_min_torque(tmp_path, capsys):
    out = tmp_path / "res"
    assert main(["plan", "--mode", "min-torque", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "cycle:" in text and "ok   dig" in text
    for name in ("result.json", "trajectory.csv", "result.npz"):
        assert (out / name).stat().st_size > 0


def test_export_html_and_compare_operator(tmp_path, capsys):
    from pathlib import Path

    res = tmp_path / "res"
    assert main(["plan", "--mode", "min-torque", "--out", str(res), "--no-figures"]) == 0
    assert main(["export-html", str(res)]) == 0
    html = (res / "cycle.html").read_text()
    assert "MeshCat.Viewer" in html and "excavatorPinProbe" in html
    # a foreign log through its column map draws its tip path (the real rig excerpt; not our machine, so a warning)
    rig = Path(__file__).resolve().parents[1] / "data" / "field_logs" / "pgcd_cx_test"
    page = tmp_path / "rig.html"
    args = ["export-html", str(res), "--log", str(rig / "sensor_data_5_motion.csv"), "--map", str(rig / "map.toml")]
    assert main([*args, "--out", str(page)]) == 0
    assert page.read_text() != html
    capsys.readouterr()
    assert main(["export-html", str(res), "--map", str(rig / "map.toml"), "--out", str(page)]) == 2
    assert "--map: a column map needs a log; give --log too" in capsys.readouterr().err
    log = Path(__file__).resolve().parents[1] / "examples" / "data" / "operator_log.csv"
    out = tmp_path / "cmp"
    assert main(["compare-operator", "--log", str(log), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "operator / min-time cycle duration" in text
    assert (out / "min_torque" / "displacement.png").stat().st_size > 10_000


def test_out_must_be_a_folder(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert main(["plan", "--out", str(f), "--no-figures"]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err


def test_out_paths_are_checked_before_the_work(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert main(["plan", "--out", str(f / "sub"), "--no-figures"]) == 2
    assert "cannot create a folder" in capsys.readouterr().err
    assert main(["simulate-log", "--soil", "loam", "--out", str(tmp_path), "--cycles", "1"]) == 2
    assert "is a folder, expected a file name" in capsys.readouterr().err


# ---------------------------------------------------------------- honest outputs (issue 10)

import os  # noqa: E402
import re  # noqa: E402
import signal  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from excavator_pin.cli import build_parser  # noqa: E402

SCRIPT = Path(__file__).resolve().parents[1] / "models" / "excavator_30t" / "cycle.toml"


def _failing_script(tmp_path: Path) -> Path:
    """The default script with a lift clearance its start pose (the dig's end) cannot meet: fails at once."""
    text = SCRIPT.read_text().replace("[dump]", "[lift.constraints]\nclearance = 5.0\n\n[dump]", 1)
    path = tmp_path / "failing.toml"
    path.write_text(text)
    return path


def _snapshot(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.fixture(scope="module")
def good_result(tmp_path_factory):
    out = tmp_path_factory.mktemp("good") / "res"
    assert main(["plan", "--mode", "min-torque", "--out", str(out)]) == 0
    return out


def test_failed_plan_never_replaces_a_good_one(good_result, tmp_path, capsys):
    import shutil

    res = tmp_path / "res"
    shutil.copytree(good_result, res)
    before = _snapshot(res)
    script = _failing_script(tmp_path)
    assert main(["plan", "--mode", "min-torque", "--script", str(script), "--out", str(res)]) == 1
    cap = capsys.readouterr()
    assert _snapshot(res) == before  # the good result is untouched
    failed = tmp_path / "res-failed"
    assert "kept as it was" in cap.err and str(failed) in cap.err
    assert "FAIL lift" in cap.out and "cycle: FAILED (1 of 4 phases: lift)" in cap.out
    assert "[lift] start" in cap.out or "[dig] end" in cap.out  # the pose to edit is named
    # every output of the failed plan says so
    assert (failed / "trajectory.csv").read_text().startswith("# FAILED: ")
    data = json.loads((failed / "result.json").read_text())
    assert data["success"] is False and data["failure"].startswith("lift:")
    assert data["phases"][1]["flags"] == ["FAILED"]
    # figures: a red banner across the top of each failed figure, none on the good ones
    from PIL import Image

    def red_top(png: Path) -> float:
        img = np.asarray(Image.open(png).convert("RGB")).astype(int)
        top = img[: img.shape[0] // 25]
        return float(np.mean((abs(top[..., 0] - 0xC0) < 12) & (top[..., 1] < 20) & (top[..., 2] < 20)))

    for name in ("displacement.png", "forces.png", "pressures.png", "flow_power.png"):
        assert red_top(failed / name) > 0.3, name
        assert red_top(res / name) < 0.01, name
    # --force replaces it
    assert main(["plan", "--mode", "min-torque", "--script", str(script), "--out", str(res), "--force"]) == 1
    assert json.loads((res / "result.json").read_text())["success"] is False
    capsys.readouterr()


def test_report_redraws_with_the_recorded_model(good_result, tmp_path, model_copy, capsys):
    import shutil

    res = tmp_path / "res"
    shutil.copytree(good_result, res)
    for p in res.glob("*.png"):
        p.unlink()
    assert main(["report", str(res)]) == 0
    assert all((res / n).stat().st_size > 10_000 for n in ("displacement.png", "forces.png", "flow_power.png"))
    # a plan made with another model folder is drawn with that model, and a changed model is refused
    other = tmp_path / "other"
    assert main(["plan", "--mode", "min-torque", "--model", str(model_copy), "--out", str(other), "--no-figures"]) == 0
    rec = json.loads((other / "result.json").read_text())["provenance"]
    assert rec["model"]["folder"] == str(model_copy.resolve()) and rec["mode"] == "min-torque"
    assert rec["script"]["path"] == str((model_copy / "cycle.toml").resolve()) and len(rec["script"]["sha256"]) == 64
    (model_copy / "machine.toml").write_text((model_copy / "machine.toml").read_text() + "# edited\n")
    assert main(["report", str(other)]) == 2
    assert "changed since the plan" in capsys.readouterr().err
    assert main(["report", str(other), "--model", str(model_copy)]) == 0  # asked for: drawn, with a warning
    assert "is not the one the result was planned with" in capsys.readouterr().err


def test_version_units_and_help(good_result, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    from excavator_pin import __version__

    assert capsys.readouterr().out.strip() == f"excavator-pin {__version__}"
    header = (good_result / "trajectory.csv").read_text().splitlines()[1].split(",")
    units = ("_s", "_rad", "_m", "_rad_s", "_m_s", "_Nm", "_N", "_Pa", "_m3_s", "_W")
    assert all(c.endswith(units) for c in header if c != "phase"), header
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, __import__("argparse")._SubParsersAction))
    missing = [
        f"{name} {'/'.join(a.option_strings) or a.dest}"
        for name, sp in sub.choices.items()
        for a in sp._actions
        if not a.help
    ]
    assert not missing, missing


def test_bad_cycles_and_json_have_clear_messages(tmp_path, capsys):
    log = Path(__file__).resolve().parents[1] / "examples" / "data" / "operator_log.csv"
    assert main(["estimate-soil", "--log", str(log), "--out", str(tmp_path / "s.json"), "--cycles", "a"]) == 2
    assert "--cycles: expected 'all' or a comma-separated list" in capsys.readouterr().err
    assert main(["estimate-soil", "--log", str(log), "--out", str(tmp_path / "s.json"), "--cycles", "-1"]) == 2
    assert main(["simulate-log", "--soil", "loam", "--cycles", "0", "--out", str(tmp_path / "l.csv")]) == 2
    assert "--cycles" in capsys.readouterr().err


# ---------------------------------------------------------------- signals sent to the real CLI


def _children(pid: int) -> list[tuple[int, str]]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
                ppid = int(stat.rsplit(")", 1)[1].split()[1])
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except (OSError, ValueError, IndexError):
                continue
            if ppid == pid:
                out.append((int(d.name), cmd))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _handles_sigterm(pid: int) -> bool:
    """The process has installed a SIGTERM handler (/proc/PID/status SigCgt), i.e. the CLI's main runs."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = int(re.search(r"^SigCgt:\s*([0-9a-f]+)", status, re.M).group(1), 16)
    return bool(caught & (1 << (signal.SIGTERM - 1)))


def _wait_for(cond, timeout=90.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        got = cond()
        if got:
            return got
        time.sleep(0.02)
    raise AssertionError("the moment to send the signal never came")


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
@pytest.mark.parametrize(
    ("moment", "sig"),
    [
        ("start", "SIGINT"),
        ("planning", "SIGTERM"),
        ("writing", "SIGINT"),
        ("writing", "SIGTERM"),
        ("html", "SIGINT"),
        ("html", "SIGTERM"),
    ],
)
def test_signal_leaves_old_or_new_and_no_server(good_result, tmp_path, moment, sig):
    import shutil
    import subprocess
    import sys

    res = tmp_path / "res"
    shutil.copytree(good_result, res)
    before = _snapshot(res)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "excavator_pin", "plan", "--mode", "min-torque", "--out", str(res), "--html"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    servers: list[int] = []
    try:
        _wait_for(lambda: _handles_sigterm(proc.pid))
        if moment == "start":
            pass
        elif moment == "planning":
            _wait_for(lambda: list(tmp_path.glob(".res.partial-*")))  # staged, before any result is written
            time.sleep(0.5)
        elif moment == "writing":
            _wait_for(lambda: any((p / "result.json").exists() for p in tmp_path.glob(".res.partial-*")))
        else:  # the meshcat server is up
            found = _wait_for(lambda: [c for c in _children(proc.pid) if "meshcat_server" in c[1]])
            servers = [pid for pid, _ in found]
        proc.send_signal(getattr(signal, sig))
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + getattr(signal, sig), err
    assert "Traceback" not in err and err.strip().count("\n") == 0, err
    assert re.match(rf"excavator-pin: interrupted by {sig}; ", err), err
    after = _snapshot(res)
    if after != before:  # then the complete new result (the signal came after the swap)
        assert "after writing" in err and {*after} >= {"result.json", "trajectory.csv", "cycle.html"}
    else:
        assert "is unchanged" in err
    assert not list(tmp_path.glob(".res.*")), list(tmp_path.iterdir())
    time.sleep(0.5)
    assert not any(_alive(pid) for pid in servers), "a meshcat server outlived the command"


# ---------------------------------------------------------------- new-user bad-input sweep (benchmarks/qa_bad_input.py)
LOG = Path(__file__).resolve().parents[1] / "examples" / "data" / "operator_log.csv"


def _err(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("excavator-pin: error:") == 1, err
    return err


def test_out_never_overwrites_an_input_or_a_foreign_file(tmp_path, capsys):
    import shutil

    log = tmp_path / "log.csv"
    shutil.copy(LOG, log)
    before = log.read_bytes()
    assert main(["estimate-soil", "--log", str(log), "--out", str(log), "--starts", "1"]) == 2
    assert "is also the input --log; it would be overwritten" in _err(capsys)
    script = tmp_path / "mine.toml"
    script.write_text(SCRIPT.read_text())
    assert main(["simulate-log", "--soil", "loam", "--cycles", "1", "--out", str(script)]) == 2
    assert "exists and is not a field log written by excavator-pin" in _err(capsys)
    assert main(["export-html", str(tmp_path), "--out", str(script)]) == 2
    assert "exists and is not an HTML page" in _err(capsys)
    assert main(["compare", "--log", str(log), "--soil", "loam", "--out", str(tmp_path)]) == 2
    assert "is also the input --log" in _err(capsys)
    assert log.read_bytes() == before and script.read_text() == SCRIPT.read_text()
    # an earlier output of the same kind may be replaced
    out = tmp_path / "sim.csv"
    assert main(["simulate-log", "--soil", "loam", "--cycles", "1", "--out", str(out)]) == 0
    assert main(["simulate-log", "--soil", "loam", "--cycles", "1", "--seed", "2", "--out", str(out)]) == 0
    assert main(["plan", "--out", "", "--no-figures"]) == 2
    assert "--out: empty" in _err(capsys)


def test_bad_arguments_name_the_option(good_result, tmp_path, capsys):
    assert main(["simulate-log", "--soil", "loam", "--cycles", "100000000", "--out", str(tmp_path / "l.csv")]) == 2
    assert "--cycles: expected a whole number from 1 to 1000" in _err(capsys)
    for argv, message in (
        (["simulate-log", "--soil", "loam", "--seed", "-1"], "--seed: expected a whole number >= 0, got -1"),
        (["simulate-log", "--soil", "loam", "--noise", "0.7"], "--noise: expected a fraction in [0, 0.5)"),
        (["estimate-soil", "--log", str(LOG), "--seed", "-3"], "--seed: expected a whole number >= 0, got -3"),
        (["estimate-soil", "--log", str(LOG), "--starts", "100000"], "--starts: expected a whole number from 1 to 200"),
    ):
        assert main([*argv, "--out", str(tmp_path / "o.txt")]) == 2
        assert message in _err(capsys)
    assert main(["simulate-log", "--soil", "sandy", "--cycles", "1", "--out", str(tmp_path / "l.csv")]) == 2
    assert "--soil: soil 'sandy': neither a preset" in _err(capsys)
    assert main(["estimate-soil", "--log", str(LOG), "--out", str(tmp_path / "s.json"), "--initial", "Clay"]) == 2
    assert "--initial: soil 'Clay'" in (err := _err(capsys)) and "did you mean 'clay'" in err
    assert main(["compare-operator", "--log", str(LOG), "--cycle", "-1", "--out", str(tmp_path / "c")]) == 2
    assert "--cycle: expected a whole number >= 0" in _err(capsys)
    assert main(["view", str(good_result), "--host", "999.1.1.1", "--duration", "1"]) == 2
    assert "--host 999.1.1.1: cannot listen on it" in _err(capsys)
    report_file = tmp_path / "report.txt"
    report_file.write_text("x")
    assert main(["report", str(good_result), "--out", str(report_file)]) == 2
    assert "exists and is not a folder" in _err(capsys)


def test_a_failed_plan_names_the_script_and_the_reason_on_stderr(tmp_path, capsys):
    script = _failing_script(tmp_path)
    out = tmp_path / "res"
    assert main(["plan", "--mode", "min-torque", "--no-figures", "--script", str(script), "--out", str(out)]) == 1
    err = _err(capsys)
    assert f"planning failed in lift (script {script}" in err and "marked FAILED" in err
    assert "lift: no trajectory can work" in err and "clearance" in err
    assert main(["export-html", str(out), "--out", str(tmp_path / "f.html")]) == 0
    assert "is a FAILED plan, not a valid trajectory" in capsys.readouterr().err


def test_build_model_then_info(tmp_path, capsys):
    sheet = Path(__file__).resolve().parents[1] / "docs" / "sheets" / "excavator_20t.toml"
    out = tmp_path / "m20"
    assert main(["build-model", str(sheet), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "design checks" in text and "total mass" in text
    assert main(["info", "--model", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data["workspace_m"]) >= {"reach", "depth", "cutting_height", "dump_height"}
    assert data["total_mass_kg"] > 15_000 and "holding" in data["design_checks"]
    bad = tmp_path / "bad.toml"
    bad.write_text(sheet.read_text().replace("[machine]", "[machine]\nspeling = 1", 1))
    assert main(["build-model", str(bad), "--out", str(tmp_path / "x")]) == 2
    assert "speling" in capsys.readouterr().err


def test_import_and_draft_script(tmp_path, capsys):
    data = Path(__file__).resolve().parent / "data"
    out = tmp_path / "imported"
    assert (
        main(
            [
                "import",
                str(data / "excavator_mjcf.xml"),
                "--map",
                str(data / "excavator_mjcf_roles.toml"),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert (out / "machine.toml").is_file()
    draft = tmp_path / "draft.toml"
    assert main(["draft-script", "--model", str(out), "--out", str(draft)]) == 0
    from excavator_pin import load_model, load_script

    assert len(load_script(load_model(out), draft).phases) == 4
    assert (
        main(
            [
                "import",
                str(data / "excavator_mjcf.xml"),
                "--map",
                str(tmp_path / "none.toml"),
                "--out",
                str(tmp_path / "x"),
            ]
        )
        == 2
    )
    assert "not found" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--duration-cap", "1.3"], "--duration-cap: only with --objective min-energy"),
        (["--objective", "min-energy", "--mode", "min-torque", "--duration-cap", "1.3"], "not with --mode min-torque"),
        (["--objective", "min-energy", "--duration-cap", "1.3"], "not with --mode min-torque"),  # its default mode
        (["--objective", "min-energy", "--mode", "min-time-direct", "--duration-cap", "0.9"], "--duration-cap 0.9:"),
        (["--hydraulics", "table1", "--reserve", "auto"], "--hydraulics table1 with --reserve auto"),
    ],
)
def test_plan_refuses_options_without_effect(tmp_path, capsys, args, says):
    out = tmp_path / "r"
    assert main(["plan", *args, "--out", str(out), "--no-figures"]) == 2
    err = _err(capsys)
    assert says in err and "duration_cap" not in err and "cycle.toml" not in err, err
    assert not out.exists()  # refused before any work


def test_min_energy_summary_says_what_was_minimised(tmp_path, capsys):
    """A min-energy plan's summary names the engine energy as what was minimised (its squared-torque figure
    is not the objective)."""
    assert main(["plan", "--objective", "min-energy", "--out", str(tmp_path / "e")]) == 0
    out = capsys.readouterr().out
    assert "min-energy cycle" in out and "energy: engine" in out
    assert "minimised: the engine energy above" in out
    # result.json says so too: the minimised quantity is the engine energy of the energy report, in J
    d = json.loads((tmp_path / "e" / "result.json").read_text())
    assert d["minimised"]["unit"] == "J" and d["minimised"]["value"] == d["energy"]["engine"] > 0
    assert d["objective_s"] == pytest.approx(d["avg_sq_torque"] * d["duration_s"])
