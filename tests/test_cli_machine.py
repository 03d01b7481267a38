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
