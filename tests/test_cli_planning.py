"""The plan command's printout (cli/planning.py): which hydraulics planned the cycle, where the energy comes from."""

from __future__ import annotations

import json

from excavator_pin.cli import main
from excavator_pin.model import default_model_path


def test_plan_header_names_the_hydraulics_and_an_uncalibrated_energy(tmp_path, capsys):
    """The shipped 20 t model has no [circuit]: it plans on Table 1, and its energy line is the design-rule
    default circuit's, uncalibrated; the shipped 30 t (calibrated circuit) says circuit, power mode."""
    m20 = default_model_path().parent / "excavator_20t"
    out = tmp_path / "r20"
    assert main(["plan", "--model", str(m20), "--mode", "min-time-direct", "--out", str(out), "--no-figures"]) == 0
    text = capsys.readouterr().out
    head = text.splitlines()[0]
    assert head.startswith("min-time-direct cycle for excavator_20t (") and head.endswith("; table1 hydraulics):")
    (energy,) = [ln for ln in text.splitlines() if ln.strip().startswith("energy")]
    assert energy.startswith("  energy (through the design-rule default circuit, uncalibrated): engine ")
    saved = json.loads((out / "result.json").read_text())
    assert saved["hydraulics"]["model"] == "table1" and saved["energy"]["engine"] > 0
    from types import SimpleNamespace

    import excavator_pin as ep
    from excavator_pin.cli.planning import _energy_note, _hydraulics_text

    m30 = ep.load_model()  # calibrated circuit: no note; a Table-1 plan of it: bookkept through the circuit
    r = SimpleNamespace(hydraulics={"model": "circuit", "work_mode": "power"})
    assert _hydraulics_text(r) == "circuit hydraulics, power mode" and _energy_note(r, m30) == ""
    r.hydraulics = {"model": "table1"}
    assert _energy_note(r, m30) == " (bookkept through the circuit)"


def test_a_model_without_cycle_toml_suggests_draft_script(model_copy, tmp_path, capsys):
    (model_copy / "cycle.toml").unlink()
    assert main(["plan", "--model", str(model_copy), "--out", str(tmp_path / "r"), "--no-figures"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "has no default motion script cycle.toml; give one with --script" in line
    assert f"excavator-pin draft-script --model {model_copy} --out {model_copy / 'cycle.toml'}" in line


def test_plan_and_compare_refuse_an_out_inside_a_motion_library(tmp_path, capsys):
    """A motion library's plan folders carry excavator-pin's marker, so `plan --out` into one would replace a
    training plan without a word: an --out that is a library or inside one (a folder holding library.json
    above it) is refused before anything is planned, and the folder is left as it was."""
    lib = tmp_path / "lib"
    plan = lib / "plans" / "min-time" / "abc"
    plan.mkdir(parents=True)
    (lib / "library.json").write_text("{}")
    (plan / "entry.json").write_text('{"keep": true}')
    for args, what in ((["plan"], "the plan"), (["plan", "--reserve", "auto"], "the plan")):
        for out in (plan, lib):
            assert main([*args, "--out", str(out), "--no-figures"]) == 2
            err = capsys.readouterr().err
            where = "is a motion library" if out == lib else f"is inside the motion library {lib.resolve()}"
            assert f"--out {out}: {where}; write {what} to a folder of its own, outside any library" in err
    assert (plan / "entry.json").read_text() == '{"keep": true}' and sorted(p.name for p in plan.iterdir()) == [
        "entry.json"
    ]
