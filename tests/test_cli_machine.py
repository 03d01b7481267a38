"""The machine commands (cli/machine.py) on imported and built models: info, import, build-model, draft-script."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from excavator_pin.cli import main

DATA = Path(__file__).resolve().parent / "data"
MJCF, ROLES = DATA / "excavator_mjcf.xml", DATA / "excavator_mjcf_roles.toml"


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "imp1"
    assert main(["import", str(MJCF), "--map", str(ROLES), "--out", str(out)]) == 0
    return out


def test_info_on_an_imported_model(imported, capsys):
    """The design checks resolve the user's joint names through [roles] (was: IndexError in design._points)."""
    capsys.readouterr()
    assert main(["info", "--model", str(imported)]) == 0
    text = capsys.readouterr().out
    assert "design checks (full bucket 2,295 kg" in text and "bucket digging 180.5 kN" in text
    assert main(["info", "--model", str(imported), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {h["cylinder"] for h in data["design_checks"]["holding"]} == {"boom", "arm", "bucket"}
    assert len(data["design_checks"]["transmission"]) == 6


def test_build_model_next_hint_and_warnings_once(tmp_path, capsys):
    """The kept cycle.toml does not load with the new model: "next:" names the new draft; each warning is
    printed once (in the report on stdout, not again on stderr); another machine's folder needs --force."""
    import shutil

    from excavator_pin.model import default_model_path

    sheets = Path(__file__).resolve().parents[1] / "docs" / "sheets"
    out = tmp_path / "m20"
    out.mkdir()
    shutil.copy(default_model_path() / "cycle.toml", out / "cycle.toml")  # the 30 t cycle: too big for 20 t
    assert main(["build-model", str(sheets / "excavator_20t.toml"), "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert cap.out.count("the kept cycle.toml does not load") == 1
    assert "the kept cycle.toml does not load" not in cap.err
    (last,) = [ln for ln in cap.out.splitlines() if ln.startswith("next:")]
    assert last == f"next: excavator-pin plan --model {out} --script {out / 'cycle.draft.toml'} --out m20_results"
    assert main(["build-model", str(sheets / "excavator_8t.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "holds the model of another machine ('excavator_20t')" in err and "--force" in err
    assert len(err.strip().splitlines()) == 1
