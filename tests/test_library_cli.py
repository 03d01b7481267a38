"""The motion library's command line and build edges a new user meets (issue 14, third new-user pass).

A mode added to an existing library, a shrunk grid, a build killed while it makes its folder, a plan folder
deleted after the build, soil files kept in the library, a ``--scheduler`` that is malformed, silent, not a
Dask scheduler or has no workers, the cold-plan command of a task's script, failed plans named by their
parameters, and the query's checks of its options. Two tests plan (one unreachable task, one task again on
one worker); the CLI tests use a copy of the session's library of conftest.py (``library_built``).
"""

from __future__ import annotations

import json
import shutil
import socket
import threading
import time

import pytest

from excavator_pin import librarybuild, librarystore
from excavator_pin.errors import ExcavatorPinError
from excavator_pin.librarybuild import MANIFEST, LibraryError, _prepare, build_library, read_index
from excavator_pin.libraryspec import (
    LibrarySpecError,
    Task,
    base_parameters,
    base_poses,
    cold_plan_command,
    load_spec,
    soil_copy,
    task_script,
)


def _spec(tmp_path, text: str, name: str = "spec.toml"):
    p = tmp_path / name
    p.write_text(text)
    return load_spec(p)


# -- an existing library: a mode added, the base script compared by its content ------------------------------


def test_a_mode_added_to_an_existing_library_is_accepted(tmp_path):
    """The base script's comment header names the spec's first mode: adding a mode in front used to be refused
    as 'built from another base script'."""
    lib = tmp_path / "lib"
    grid = "[grid]\ndig_x = [7.0, 7.6]\n"
    _prepare(lib, _spec(tmp_path, 'modes = ["min-time-direct"]\n' + grid, "a.toml"))
    _, _, manifest = _prepare(lib, _spec(tmp_path, 'modes = ["min-time", "min-time-direct"]\n' + grid, "b.toml"))
    assert manifest["modes"] == ["min-time", "min-time-direct"]
    assert json.loads((lib / MANIFEST).read_text())["modes"] == ["min-time", "min-time-direct"]


def test_a_moved_base_script_is_the_same_base_but_another_one_is_refused(tmp_path):
    """The header's source path (e.g. a re-installed package) is not the script; a changed table is."""
    from excavator_pin.model import load_model
    from excavator_pin.script import default_script_path

    lib = tmp_path / "lib"
    spec_text = 'modes = ["min-time-direct"]\n[grid]\ndig_x = [7.0, 7.6]\n'
    _prepare(lib, _spec(tmp_path, spec_text))
    m = json.loads((lib / MANIFEST).read_text())
    source = m["base_script"]["source"]
    assert "base/script.toml" not in source  # the spec's base script, not the library's copy of it
    m["base_script"]["text"] = m["base_script"]["text"].replace("# Base script: ", "# Base script: /old/place", 1)
    (lib / MANIFEST).write_text(json.dumps(m))
    _prepare(lib, _spec(tmp_path, spec_text))  # accepted
    assert json.loads((lib / MANIFEST).read_text())["base_script"]["source"] == source

    cycle = default_script_path(load_model(None)).read_text()
    assert "box_height = 2.9" in cycle
    (tmp_path / "other.toml").write_text(cycle.replace("box_height = 2.9", "box_height = 2.7"))
    other = 'script = "other.toml"\n' + spec_text
    with pytest.raises(LibraryError, match="another base script"):
        _prepare(lib, _spec(tmp_path, other, "other_spec.toml"))


# -- --scheduler ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("address", ["notanaddress", "tcp://host", "http://127.0.0.1:8787", "tcp://host:abc"])
def test_a_malformed_scheduler_address_is_refused_before_the_library_is_made(tmp_path, address):
    spec = _spec(tmp_path, 'modes = ["min-time-direct"]\n[grid]\ndig_x = [7.0, 7.6]\n')
    with pytest.raises(LibraryError, match=r"--scheduler .*expected a Dask scheduler address such as tcp://"):
        build_library(spec, tmp_path / "lib", scheduler=address)
    assert not (tmp_path / "lib").exists()


class _Server:
    """A TCP server on 127.0.0.1 that is not a Dask scheduler: it says nothing, or sends ``reply``."""

    def __init__(self, reply: bytes = b"") -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(4)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.reply, self.conns = reply, []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(c)
            if self.reply:
                c.sendall(self.reply)

    def close(self) -> None:
        for c in self.conns:
            c.close()
        self.sock.close()


@pytest.mark.parametrize(
    "reply, match",
    [
        (b"", "no Dask scheduler answered there within 1 s"),  # Dask itself waits for its handshake forever
        (b"HTTP/1.0 400 Bad request\r\n\r\n" * 4, "does not speak Dask's protocol"),  # (read as a frame length)
    ],
)
def test_a_server_that_is_not_a_dask_scheduler_is_named_in_time(monkeypatch, reply, match):
    monkeypatch.setattr(librarybuild, "SCHEDULER_TIMEOUT_S", 1.0)
    server = _Server(reply)
    try:
        t0 = time.monotonic()
        with pytest.raises(LibraryError, match=match) as exc:
            librarybuild._cluster(1, server.address)
        assert time.monotonic() - t0 < 10
        assert server.address in str(exc.value)
    finally:
        server.close()


def test_a_scheduler_without_workers_is_named_and_one_with_a_worker_is_used(monkeypatch):
    """A scheduler with no worker used to end the build with Dask's bare 'No valid workers found'."""
    from distributed import LocalCluster

    monkeypatch.setattr(librarybuild, "SCHEDULER_TIMEOUT_S", 1.0)
    with LocalCluster(
        n_workers=0, processes=False, protocol="tcp", host="127.0.0.1", dashboard_address=None
    ) as cluster:
        with pytest.raises(LibraryError, match=r"has no workers .*dask worker tcp://127\.0\.0\.1:\d+ --nthreads 1"):
            librarybuild._cluster(1, cluster.scheduler_address)
        cluster.scale(1)
        monkeypatch.setattr(librarybuild, "SCHEDULER_TIMEOUT_S", 20.0)
        client, local = librarybuild._cluster(1, cluster.scheduler_address)
        try:
            assert local is None and len(client.scheduler_info()["workers"]) == 1
        finally:
            client.close()


# -- the spec's messages ----------------------------------------------------------------------------------------


def test_a_missing_soil_file_is_named_once_with_where_it_was_looked_for(tmp_path):
    p = tmp_path / "spec.toml"
    p.write_text('modes = ["min-time-direct"]\n[grid]\nsoil = ["loam", "my_soil.json"]\n')
    with pytest.raises(LibrarySpecError) as exc:
        load_spec(p)
    msg = str(exc.value)
    assert msg.count("'my_soil.json'") == 1  # was "soil 'my_soil.json': soil 'my_soil.json': ..."
    assert "neither a preset" in msg and str(tmp_path / "my_soil.json") in msg and str(p) in msg


def test_a_folder_given_as_the_spec_is_named_as_a_folder(tmp_path):
    with pytest.raises(LibrarySpecError, match="is a folder; expected the library spec, a TOML file"):
        load_spec(tmp_path)


# -- a task's script: the cold plan it names ----------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["min-time-direct", "min-torque"])
def test_the_task_scripts_cold_plan_command_plans_the_same_task(tmp_path, mode):
    """``plan``'s defaults are min-time and the shipped machine: the header's command names the library's mode
    and model, and the CLI's own parser reads it so."""
    import shlex

    from excavator_pin.cli import build_parser
    from excavator_pin.model import load_model
    from excavator_pin.script import load_script

    model = load_model(None)
    base = load_script(model)
    task = Task(mode, 7.3, 0.8, 1.4, 6.0, "loam")
    text, _ = task_script(model, base, base_poses(model, base), task, base_parameters(model, base))
    line = next(x for x in text.splitlines() if "Plan it cold with:" in x)
    cmd = line.split("Plan it cold with: ", 1)[1].replace("THIS_FILE", str(tmp_path / "s.toml"))
    argv = shlex.split(cmd)
    assert argv[0] == "excavator-pin"
    args = build_parser().parse_args([*argv[1:], "--out", str(tmp_path / "cold")])
    assert args.command == "plan" and args.mode == mode and args.script == str(tmp_path / "s.toml")
    assert args.model == str(model.folder)
    assert cold_plan_command("q dir/script.toml", mode, model, out="q_cold").startswith(
        "excavator-pin plan --script 'q dir/script.toml'"
    )


def test_a_task_label_names_its_parameters():
    assert Task("min-time", 7.3, 0.0, 1.4, 6.1, "loam").label == (
        "min-time dig_x = 7.3 m, dig_depth none, truck_swing = 1.4 rad, truck_distance = 6.1 m, soil loam"
    )
    assert "soil my_soil.json" in Task("min-time", 7.3, 0.8, 1.4, 6.1, "/x/y/my_soil.json").label


def test_a_failed_plan_is_reported_by_its_parameters(tmp_path):
    """The build's first failures name the task (was only its hash folder, plans/MODE/HASH)."""
    spec = _spec(tmp_path, 'modes = ["min-time-direct"]\n[grid]\ndig_x = [10.3]\n')
    rep = build_library(spec, tmp_path / "lib", workers=1)
    assert rep.failed == 1 and len(rep.failures) == 1
    what, msg = rep.failures[0]
    assert what.startswith("min-time-direct dig_x = 10.3 m,") and "(plans/min-time-direct/" in what
    assert "unreachable pose" in msg
    assert json.loads((tmp_path / "lib" / "build.json").read_text())["failures"][0][0] == what


# -- the command line on a built library ----------------------------------------------------------------------------


@pytest.fixture
def fitted_copy(library_built, tmp_path):
    """A copy of the session's library (conftest.py), fitted."""
    from excavator_pin.library import MotionLibrary

    lib = tmp_path / "lib"
    shutil.copytree(library_built["lib"], lib, ignore=shutil.ignore_patterns(".lock"))
    MotionLibrary.load(lib).fit()
    return lib


def _cli(capsys, *argv) -> tuple[int, str, str]:
    from excavator_pin.cli import main

    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_query_names_every_missing_parameter_as_an_option(fitted_copy, tmp_path, capsys):
    rc, _, err = _cli(capsys, "library", "query", str(fitted_copy), "--out", str(tmp_path / "q"))
    assert rc == 2 and "Traceback" not in err
    assert "give --dig-x, --truck-swing (" in err  # (was "dig_x: give a value", one parameter per attempt)
    assert "dig_x 7 .. 7.6 m; truck_swing 1.3 .. 1.5708 rad" in err
    assert not (tmp_path / "q").exists()
    rc, _, err = _cli(capsys, "library", "query", str(fitted_copy), "--mode", "min-time", "--out", str(tmp_path / "q"))
    assert rc == 2 and f"--mode min-time: the library {fitted_copy} holds min-time-direct" in err


def test_query_of_an_unfitted_library_says_how_to_fit_it(library_built, tmp_path, capsys):
    lib = tmp_path / "lib"
    shutil.copytree(library_built["lib"], lib, ignore=shutil.ignore_patterns(".lock", "fit"))
    rc, _, err = _cli(capsys, "library", "query", str(lib), "--out", str(tmp_path / "q"))
    assert rc == 2 and f"not fitted yet (run: excavator-pin library fit {lib})" in err


def test_query_into_a_library_folder_is_refused_as_such(fitted_copy, capsys):
    rc, _, err = _cli(capsys, "library", "query", str(fitted_copy), "--dig-x", "7.3", "--out", str(fitted_copy))
    assert rc == 2 and "is a motion library; write the query to a folder of its own" in err


def test_query_prints_the_cold_plan_that_compares(fitted_copy, tmp_path, capsys):
    q = tmp_path / "q"
    argv = ["library", "query", str(fitted_copy), "--dig-x", "7.3", "--truck-swing", "1.4", "--retime"]
    rc, out, err = _cli(capsys, *argv, "--out", str(q), "--no-figures")
    assert rc in (0, 1), err
    line = next(x for x in out.splitlines() if "the same task planned cold, to compare:" in x)
    assert f"--script {q}/script.toml --mode min-time-direct --model " in line and f"--out {q}_cold" in line
    header = (q / "script.toml").read_text()
    assert "--mode min-time-direct --model " in header


def test_build_warns_that_workers_are_ignored_with_a_scheduler(tmp_path, capsys):
    (tmp_path / "spec.toml").write_text('modes = ["min-time-direct"]\n[grid]\ndig_x = [7.0, 7.6]\n')
    argv = ["library", "build", str(tmp_path / "spec.toml"), "--out", str(tmp_path / "lib")]
    rc, _, err = _cli(capsys, *argv, "--workers", "3", "--scheduler", "notanaddress")
    assert rc == 2 and "--workers 3 is ignored with --scheduler" in err and "expected a Dask scheduler" in err
    rc, _, err = _cli(capsys, *argv, "--scheduler", "notanaddress")
    assert rc == 2 and "ignored" not in err


def test_an_interrupted_build_says_how_many_plans_are_stored(library_built, tmp_path, capsys, monkeypatch):
    from excavator_pin.cli._common import Interrupted

    lib = tmp_path / "lib"
    shutil.copytree(library_built["lib"], lib, ignore=shutil.ignore_patterns(".lock"))
    n = len(read_index(lib)[0])

    def interrupted(*a, **k):
        raise Interrupted(15)

    monkeypatch.setattr(librarybuild, "build_library", interrupted)
    rc, _, err = _cli(capsys, "library", "build", str(library_built["spec"]), "--out", str(lib))
    assert rc == 143
    assert f"stored in {lib} ({n} in its index); run the same command again" in err
    rc, _, err = _cli(capsys, "library", "build", str(library_built["spec"]), "--out", str(tmp_path / "new"))
    assert rc == 143 and f"interrupted: before {tmp_path / 'new'} was made; run the same" in err


# -- soil files: the library keeps its own copy ---------------------------------------------------------------------


def _soil_json(path, gamma: float) -> None:
    from excavator_pin.soil import PRESETS

    p = PRESETS["loam"]
    path.write_text(json.dumps({"delta": p.delta, "phi": p.phi, "beta": p.beta, "gamma": gamma, "c": p.c}))


def test_a_soil_file_is_copied_into_the_library_and_read_from_there(tmp_path):
    """The library's plans and queries read its copy: a moved or edited original changes nothing (before, a
    moved file ended the query with a bare '[Errno 2]' and an edited one was silently used)."""
    from excavator_pin.librarytask import TaskScripts
    from excavator_pin.soil import load_soil

    soil = tmp_path / "my_soil.json"
    _soil_json(soil, 2000.0)
    spec = _spec(tmp_path, 'modes = ["min-time-direct"]\n[grid]\ndig_x = [7.0, 7.6]\nsoil = ["my_soil.json"]\n')
    lib = tmp_path / "lib"
    model, script, manifest = _prepare(lib, spec)
    assert manifest["grid"]["soil"] == [str(soil.resolve())]
    original = soil.read_bytes()
    task = Task("min-time-direct", 7.3, 0.0, 1.5708, 6.0, str(soil.resolve()))
    scripts = TaskScripts(model, script, base_poses(model, script), manifest["base"])

    _soil_json(soil, 2600.0)  # edited after the build
    _, files = task_script(model, script, base_poses(model, script), task, manifest["base"])
    assert files["soil.json"] == original
    assert scripts.fast(task).soil.gamma == 2000.0
    soil.unlink()  # moved away
    _, files = task_script(model, script, base_poses(model, script), task, manifest["base"])
    assert files["soil.json"] == original
    assert scripts.load(task)[0].soil.gamma == 2000.0  # the script a polish plans from
    assert load_soil(soil_copy(lib / "base" / "script.toml", str(soil.resolve()))).gamma == 2000.0


def test_a_soil_file_changed_since_the_build_is_refused_on_resume(tmp_path):
    soil = tmp_path / "my_soil.json"
    _soil_json(soil, 2000.0)
    text = 'modes = ["min-time-direct"]\n[grid]\ndig_x = [7.0, 7.6]\nsoil = ["loam", "my_soil.json"]\n'
    _prepare(tmp_path / "lib", _spec(tmp_path, text))
    _soil_json(soil, 2000.0)  # rewritten, the same soil: resumes
    _prepare(tmp_path / "lib", _spec(tmp_path, text))
    _soil_json(soil, 2600.0)
    with pytest.raises(LibraryError, match=r"spec\.toml: \[grid\] soil .*my_soil\.json: the file changed since"):
        _prepare(tmp_path / "lib", _spec(tmp_path, text))


def test_a_library_without_its_soil_copy_names_the_missing_file(tmp_path):
    """A library built before soil files were copied reads the original; gone, it is named (was '[Errno 2]')."""
    from excavator_pin.libraryspec import soil_file

    with pytest.raises(LibrarySpecError, match=r"soil file /nowhere/s\.json \(a soil of the library's plans\): not"):
        soil_file(tmp_path / "base" / "script.toml", "/nowhere/s.json")


def test_query_names_a_missing_soil_as_an_option_and_finds_a_soil_file_by_its_name(tmp_path):
    from types import SimpleNamespace

    from excavator_pin.cli.library import _check_given

    soil = str(tmp_path / "site" / "my_soil.json")
    grid = {"dig_x": [7.0], "dig_depth": [0.0], "truck_swing": [1.5], "truck_distance": [6.0], "soil": ["loam", soil]}
    lib = SimpleNamespace(
        folder=tmp_path / "lib", fits={("min-time", "loam"): 1}, manifest={"grid": grid, "modes": ["min-time"]}
    )
    asked = dict.fromkeys(("dig_x", "dig_depth", "truck_swing", "truck_distance"))
    with pytest.raises(LibraryError, match=r"varies soil: give --soil \(its soils: loam, my_soil\.json\)"):
        _check_given(lib, asked, None, None)  # (was "soil: give one of [...]", by the API's name)
    assert _check_given(lib, asked, None, "my_soil.json") == soil  # from another folder, by the file's name
    assert _check_given(lib, asked, None, "loam") == "loam"
    assert _check_given(lib, asked, None, "other.json") == "other.json"  # (the query names it as not in the library)


def test_a_failed_polish_does_not_suggest_polishing(fitted_copy, tmp_path, capsys, monkeypatch):
    """A generated motion that breaks a limit suggests --polish; a polished plan that failed did not need that."""
    from dataclasses import replace

    from excavator_pin.library import MotionLibrary

    real = MotionLibrary.query

    def failed(self, *a, polished=False, **k):
        r = real(self, *a, **k)
        r.phases[1] = replace(r.phases[1], success=False, message="lift: made to fail by the test")
        r.provenance["library"].update(polished=polished, polish_time_s=0.1)
        return r

    argv = ["library", "query", str(fitted_copy), "--dig-x", "7.3", "--truck-swing", "1.4", "--no-figures"]
    monkeypatch.setattr(MotionLibrary, "query", lambda self, *a, **k: failed(self, *a, polished=True, **k))
    rc, _, err = _cli(capsys, *argv, "--out", str(tmp_path / "q1"))
    assert rc == 1 and "the polished plan failed in " in err and "--polish plans it" not in err
    monkeypatch.setattr(MotionLibrary, "query", lambda self, *a, **k: failed(self, *a, **k))
    rc, _, err = _cli(capsys, *argv, "--out", str(tmp_path / "q2"))
    assert rc == 1 and "the generated motion breaks a limit in " in err and "; --polish plans it from there" in err


def test_a_truck_box_over_the_swing_axis_names_the_spec(tmp_path):
    """Truck refuses such a box itself: its message had neither the spec nor [grid]."""
    p = tmp_path / "spec.toml"
    p.write_text('modes = ["min-time-direct"]\n[grid]\ntruck_distance = [1.0, 6.0]\n')
    with pytest.raises(
        ExcavatorPinError, match=r"spec\.toml: \[grid\] truck_distance = 1 m, truck_swing = .* swing axis"
    ):
        build_library(load_spec(p), tmp_path / "lib")
    assert not (tmp_path / "lib").exists()


@pytest.mark.parametrize(
    "line, file, match",
    [
        ('model = "notmodel"', "notmodel/readme.txt", r"spec\.toml: model = .*notmodel: no machine\.toml"),
        ('script = "bad.toml"', "bad.toml", r"spec\.toml: script = .*bad\.toml: \[dig\] field 'end' missing"),
    ],
)
def test_the_specs_model_and_script_errors_name_the_spec_field(tmp_path, line, file, match):
    (tmp_path / file).parent.mkdir(parents=True, exist_ok=True)
    (tmp_path / file).write_text("[dig]\nstart = { x = 7 }\n")
    p = tmp_path / "spec.toml"
    p.write_text(f'{line}\nmodes = ["min-time-direct"]\n[grid]\ndig_x = [7.0, 7.6]\n')
    with pytest.raises(ExcavatorPinError, match=match) as exc:
        build_library(load_spec(p), tmp_path / "lib")
    assert str(exc.value).count(str(tmp_path / file.split("/")[0])) == 1  # the path once, not twice


def test_query_of_a_library_without_a_successful_plan_says_so(tmp_path, capsys):
    """Not 'not fitted yet (run: library fit)': the fit would refuse it too."""
    lib = tmp_path / "lib"
    _prepare(lib, _spec(tmp_path, 'modes = ["min-time-direct"]\n[grid]\ndig_x = [7.0, 7.6]\n'))
    line = {"key": "k", "mode": "min-time-direct", "params": {}, "folder": None, "success": False, "message": "x"}
    line.update(duration_s=None, objective_s=None, solve_time_s=None)
    (lib / "index.jsonl").write_text(json.dumps(line) + "\n")
    rc, _, err = _cli(capsys, "library", "query", str(lib), "--dig-x", "7.3", "--out", str(tmp_path / "q"))
    assert rc == 2 and "no plan of the library succeeded (1 failed;" in err and "index.jsonl" in err


# -- a new library is made whole: a kill while it is made leaves nothing the next build refuses ---------------------


class _Killed(BaseException):
    pass


def test_a_build_killed_while_making_its_library_runs_again(tmp_path, monkeypatch):
    """SIGINT 1.5 s into a new build (while the model was copied) left model/ and base/ without library.json,
    and the same command then said 'exists, is not empty and holds no library.json: not a motion library'."""
    spec = _spec(tmp_path, 'modes = ["min-time-direct"]\n[grid]\ndig_x = [7.0, 7.6]\n')
    lib = tmp_path / "lib"
    real = librarystore.write_json

    def killed(path, data):
        if path.name == MANIFEST:
            raise _Killed
        return real(path, data)

    monkeypatch.setattr(librarystore, "write_json", killed)  # the manifest is written where the folder is made
    with pytest.raises(_Killed):
        _prepare(lib, spec)
    assert not lib.exists() and not list(tmp_path.glob(".lib.partial-*"))
    monkeypatch.setattr(librarystore, "write_json", real)
    _prepare(lib, spec)
    assert (lib / MANIFEST).is_file() and (lib / "model" / "machine.toml").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lib", "spec.toml"]


def test_the_start_of_a_library_an_older_build_left_is_made_again_but_other_files_are_kept(tmp_path):
    spec = _spec(tmp_path, 'modes = ["min-time-direct"]\n[grid]\ndig_x = [7.0, 7.6]\n')
    lib = tmp_path / "lib"
    (lib / "model").mkdir(parents=True)
    (lib / "model" / "machine.toml").write_text("half")
    (lib / "base").mkdir()
    (lib / "base" / "script.toml").write_text("# Motion script of the base of a motion library (excavator-pin)\n")
    _prepare(lib, spec)
    assert (lib / MANIFEST).is_file() and (lib / "model" / "machine.toml").read_text() != "half"

    other = tmp_path / "other"
    (other / "base").mkdir(parents=True)
    (other / "base" / "script.toml").write_text("[dig]\n")  # not ours
    with pytest.raises(LibraryError, match="holds no library.json: not a motion library"):
        _prepare(other, spec)
    assert (other / "base" / "script.toml").read_text() == "[dig]\n"
    empty = tmp_path / "empty"
    empty.mkdir()
    _prepare(empty, spec)  # an empty folder made beforehand
    assert (empty / MANIFEST).is_file()


def test_a_plan_whose_folder_is_gone_is_planned_again(library_built, tmp_path):
    """The index said done, the folder was deleted (or not copied): the build said '6 already done' for ever."""
    lib = tmp_path / "lib"
    shutil.copytree(library_built["lib"], lib, ignore=shutil.ignore_patterns(".lock"))
    entries = [e for e in read_index(lib)[0].values() if e["success"]]
    shutil.rmtree(lib / entries[0]["folder"])
    rep = build_library(load_spec(library_built["spec"]), lib, workers=1)
    assert rep.missing == 1 and rep.planned == 1 and rep.skipped == rep.total - 1
    assert (lib / entries[0]["folder"] / "result.json").is_file()
    again = read_index(lib)[0]
    assert len(again) == rep.total and again[entries[0]["key"]]["success"]


def test_a_shrunk_grid_keeps_what_the_library_holds_for_its_queries(tmp_path):
    """A spec with fewer values than the library's plans: its grid said truck_swing = [1.2] only, and a query
    without --truck-swing was silently generated at 1.2 from a fit over truck_swing 1.2 .. 1.5708."""
    lib = tmp_path / "lib"
    _prepare(lib, _spec(tmp_path, "[grid]\ndig_x = [7.0, 7.6]\ntruck_swing = [1.2, 1.5708]\n", "a.toml"))
    _, _, manifest = _prepare(lib, _spec(tmp_path, "[grid]\ndig_x = [7.0, 7.3]\ntruck_swing = [1.2]\n", "b.toml"))
    assert manifest["grid"]["truck_swing"] == [1.2, 1.5708] and manifest["grid"]["dig_x"] == [7.0, 7.3, 7.6]
    assert manifest["build_grid"]["truck_swing"] == [1.2] and manifest["build_grid"]["dig_x"] == [7.0, 7.3]
    assert json.loads((lib / MANIFEST).read_text())["grid"] == manifest["grid"]


def test_the_scheduler_probe_runs_inside_an_event_loop(monkeypatch):
    """A notebook calls build_library inside a running event loop: asyncio.run there raised RuntimeError."""
    import asyncio

    monkeypatch.setattr(librarybuild, "SCHEDULER_TIMEOUT_S", 1.0)
    server = _Server()

    async def in_a_loop():
        with pytest.raises(LibraryError, match="no Dask scheduler answered there within 1 s"):
            librarybuild._probe_scheduler(server.address, 1.0)

    try:
        asyncio.run(in_a_loop())
    finally:
        server.close()


def test_a_library_folder_that_cannot_be_made_is_named(tmp_path):
    (tmp_path / "file").write_text("x")
    spec = _spec(tmp_path, 'modes = ["min-time-direct"]\n[grid]\ndig_x = [7.0, 7.6]\n')
    with pytest.raises(LibraryError, match=r"--out .*file/lib: cannot make a folder in .*file \("):
        _prepare(tmp_path / "file" / "lib", spec)  # (was '[Errno 20] ...: .../.lib.partial-...')


# -- fourth new-user pass: query output folders, what a polish re-checked, --retime with --polish, --search ------


def test_a_query_into_a_folder_inside_a_library_is_refused(fitted_copy, capsys):
    """A library's plan, base and fit folders carry excavator-pin's marker: a query's --out there used to
    replace a training plan (its entry.json and hessians.npz lost) or the base script without a word."""
    plan = next(p for p in (fitted_copy / "plans" / "min-time-direct").iterdir() if (p / "entry.json").is_file())
    before = sorted(x.name for x in plan.iterdir())
    base = (fitted_copy / "base" / "script.toml").read_text()
    argv = ["library", "query", str(fitted_copy), "--dig-x", "7.3", "--truck-swing", "1.4", "--no-figures"]
    for out in (plan, fitted_copy / "base", fitted_copy / "plans" / "new"):
        rc, _, err = _cli(capsys, *argv, "--out", str(out))
        assert rc == 2 and "Traceback" not in err, err
        assert f"--out {out}: is inside the motion library {fitted_copy.resolve()}; write the query to a" in err
    assert sorted(x.name for x in plan.iterdir()) == before and "entry.json" in before
    assert (fitted_copy / "base" / "script.toml").read_text() == base
    assert not (fitted_copy / "plans" / "new").exists() and not plan.with_name(plan.name + "-failed").exists()


def test_a_polish_says_it_did_not_recheck_the_generated_motion(fitted_copy, tmp_path, capsys):
    """A polish without --retime or --dense does not re-check the generated motion it starts from: the query
    line said 'with the 151-sample re-check' and result.json recorded the samples of a check never run."""
    argv = ["library", "query", str(fitted_copy), "--dig-x", "7.3", "--truck-swing", "1.4", "--no-figures", "--polish"]
    rc, out, err = _cli(capsys, *argv, "--out", str(tmp_path / "p"))
    assert rc == 0, err
    assert "ms, not re-checked: the polish verifies its own result (the first query" in out and "re-check (" not in out
    rec = json.loads((tmp_path / "p" / "result.json").read_text())["provenance"]["library"]
    assert rec["generated_success"] is None and rec["recheck_samples"] is None
    rc, out, err = _cli(capsys, *argv, "--dense", "--out", str(tmp_path / "d"))
    assert rc == 0, err
    rec = json.loads((tmp_path / "d" / "result.json").read_text())["provenance"]["library"]
    assert rec["generated_success"] in (True, False) and set(rec["recheck_samples"]) == {
        "dig",
        "lift",
        "dump",
        "return",
    }
    assert "ms with the re-check on dig " in out and "(--dense)" in out and "not re-checked" not in out


def test_retime_with_a_polish_says_which_motion_the_polish_started_from():
    """A min-time polish starts from the min-time-direct plans' motion as generated: --retime slowed the
    min-time motion, which the polish did not use (the line said the polish's start was slowed down)."""
    from excavator_pin.cli.library import _retimed

    rec = {"polished": True, "retimed": {"dig": 1.085}, "asked_mode": "min-time", "start_mode": "min-time-direct"}
    line = _retimed(rec)
    assert "generated min-time motion was slowed down (dig x1.0850)" in line
    assert "polish started from the library's min-time-direct motion, as generated" in line
    line = _retimed({**rec, "start_mode": "min-time"})
    assert line == "the generated motion the polish started from was slowed down: dig x1.0850"
    assert _retimed({"polished": False, "retimed": {"dig": 1.085}}) == "slowed down to hold every limit: dig x1.0850"


def test_search_without_a_min_time_polish_is_named_by_its_options(fitted_copy, tmp_path, capsys):
    argv = ["library", "query", str(fitted_copy), "--dig-x", "7.3", "--truck-swing", "1.4", "--search"]
    rc, _, err = _cli(capsys, *argv, "--out", str(tmp_path / "q"))
    assert rc == 2 and "Traceback" not in err
    assert "--search: min-time's line search below a polished duration needs polish=True / --polish and mode " in err
    assert "(this query: polish False, mode min-time-direct)" in err and not (tmp_path / "q").exists()


def test_the_default_mode_of_a_query_is_the_first_by_name(tmp_path, capsys):
    """The manifest lists a library's modes by name, whatever the spec's order: --help said 'its first'."""
    from excavator_pin.cli import main

    lib = tmp_path / "lib"
    _, _, manifest = _prepare(lib, _spec(tmp_path, 'modes = ["min-time-direct", "min-time"]\n[grid]\ndig_x = [7.0]\n'))
    assert manifest["modes"][0] == "min-time"
    with pytest.raises(SystemExit):
        main(["library", "query", "--help"])
    text = " ".join(capsys.readouterr().out.split()).replace("- ", "-")  # (argparse wraps at hyphens)
    assert "(default: the first of its modes by name: min-time, min-time-direct, min-torque)" in text


def test_a_build_interrupted_after_its_last_plan_says_only_the_fit_is_left(
    library_built, tmp_path, capsys, monkeypatch
):
    """A SIGTERM while the cluster closed after the last plan said 'run the same command again to plan the rest'."""
    from excavator_pin.cli._common import Interrupted

    lib = tmp_path / "lib"
    shutil.copytree(library_built["lib"], lib, ignore=shutil.ignore_patterns(".lock"))
    n = len(read_index(lib)[0])

    def interrupted(*a, progress=None, **k):
        progress({"done": n, "failed": 0, "remaining": 0, "total": n})
        raise Interrupted(15)

    monkeypatch.setattr(librarybuild, "build_library", interrupted)
    rc, _, err = _cli(capsys, "library", "build", str(library_built["spec"]), "--out", str(lib))
    assert rc == 143
    assert f"every task is planned and stored in {lib} ({n} in its index); run the same command again to fit it" in err
    assert "plan the rest" not in err


def test_a_build_interrupted_while_fitting_says_the_plans_are_stored(library_built, tmp_path, capsys, monkeypatch):
    """(It said 'interrupted by SIGINT; nothing was written'.)"""
    from excavator_pin.cli._common import Interrupted
    from excavator_pin.library import MotionLibrary

    lib = tmp_path / "lib"
    shutil.copytree(library_built["lib"], lib, ignore=shutil.ignore_patterns(".lock"))

    def interrupted(self):
        raise Interrupted(2)

    monkeypatch.setattr(MotionLibrary, "fit", interrupted)
    rc, _, err = _cli(capsys, "library", "build", str(library_built["spec"]), "--out", str(lib))
    assert rc == 130 and "nothing was written" not in err
    assert (
        f"interrupted while fitting: every plan is stored in {lib}; fit it with: excavator-pin library fit {lib}" in err
    )


def test_a_query_of_a_fit_older_than_the_index_warns(library_built, tmp_path, capsys):
    """Plans added after the fit (a build resumed with --no-fit) were silently left out of every query."""
    from excavator_pin.cli.library import _unfitted
    from excavator_pin.library import MotionLibrary

    lib = tmp_path / "lib"
    shutil.copytree(library_built["lib"], lib, ignore=shutil.ignore_patterns(".lock", "fit"))
    index = lib / librarybuild.INDEX
    full = index.read_text()
    lines = full.splitlines(keepends=True)
    n = sum(json.loads(x)["success"] for x in lines)
    index.write_text("".join(lines[:-1]))  # the fit of all plans but the last
    MotionLibrary.load(lib).fit()
    index.write_text(full)
    assert _unfitted(MotionLibrary.load(lib)) == {("min-time-direct", "loam"): (n - 1, n)}
    argv = ["library", "query", str(lib), "--dig-x", "7.3", "--truck-swing", "1.4", "--no-figures"]
    rc, _, err = _cli(capsys, *argv, "--out", str(tmp_path / "q"))
    assert rc in (0, 1) and "Traceback" not in err
    assert f"warning: {lib}: its fit holds fewer successful plans than its index (min-time-direct / loam: " in err
    assert (
        f"{n - 1} of {n}); the query generates from the fit as stored (refit: excavator-pin library fit {lib})" in err
    )
    MotionLibrary.load(lib).fit()
    assert _unfitted(MotionLibrary.load(lib)) == {}
    rc, _, err = _cli(capsys, *argv, "--out", str(tmp_path / "q2"))
    assert "fewer successful plans" not in err
