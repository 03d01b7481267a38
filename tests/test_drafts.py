"""draft_script: a truck-loading script drafted from any model's workspace loads and keeps the truck clear."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import pytest

import excavator_pin as ep
import excavator_pin.truck as truck_mod
from excavator_pin.drafts import draft_script
from excavator_pin.kinematics import bucket_pose, workspace
from excavator_pin.script import load_script

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

MODELS = Path(__file__).resolve().parent.parent / "models"
SHIPPED = sorted(p.name for p in MODELS.iterdir() if (p / "machine.toml").is_file())


@pytest.mark.parametrize("name", SHIPPED)
def test_draft_script_loads_and_fits_the_workspace(name: str, tmp_path: Path) -> None:
    model = ep.load_model(MODELS / name)
    text = draft_script(model)
    path = tmp_path / "cycle.toml"
    path.write_text(text)
    script = load_script(model, path)
    assert not script.warnings
    ws = workspace(model)
    dig = next(p for p in script.phases if p.name == "dig")
    dump = next(p for p in script.phases if p.name == "dump")
    # dig in front of the machine, inside the reach; dump to the side, above the truck, below the dump height
    start = bucket_pose(model, dig.start)
    assert abs(start.swing) < 1e-9 and 0.3 * ws.reach < start.x < ws.reach
    end = bucket_pose(model, dump.end)
    truck = tomllib.loads(text)["truck"]
    assert abs(end.swing - truck["swing"]) < 1e-6
    assert truck["box_height"] < end.z < ws.dump_height + 1e-6
    fp = truck_mod.machine_footprint(model)
    assert truck["distance"] - 0.5 * truck["box_width"] > fp.tail_radius


def test_draft_script_moves_the_truck_out_of_a_wide_tail_swing(monkeypatch, model, tmp_path: Path) -> None:
    """With a (pretended) tail swing radius the default truck position would hit, the dump moves outward."""
    real = truck_mod.machine_footprint(model)
    plain = tomllib.loads(draft_script(model))["truck"]
    wide = plain["distance"] - 0.5 * plain["box_width"] + 0.5  # the near side would be 0.5 m inside the circle
    monkeypatch.setattr(truck_mod, "machine_footprint", lambda m: dataclasses.replace(real, tail_radius=wide))
    text = draft_script(model)
    truck = tomllib.loads(text)["truck"]
    assert truck["distance"] - 0.5 * truck["box_width"] >= wide + 0.25
    assert truck["distance"] > plain["distance"] + 0.7
    path = tmp_path / "cycle.toml"
    path.write_text(text)
    load_script(model, path)  # the real checks: load over the box, truck clear of the real machine


def test_draft_script_warns_when_it_moves_a_pose(caplog) -> None:
    """Like build-model's "draft cycle: ..." warnings: the shipped 20 t's scaled dump pose is out of reach and
    moved; draft_script says so (logged as a warning), and the moved pose is the one in the script."""
    import logging

    model = ep.load_model(MODELS / "excavator_20t")
    with caplog.at_level(logging.WARNING, logger="excavator_pin.drafts"):
        text = draft_script(model)
    (msg,) = [r.getMessage() for r in caplog.records if "dump_end" in r.getMessage()]
    assert msg.startswith("draft script: dump_end: the scaled pose") and "out of reach; used (5.580, 3.518) m" in msg
    end = tomllib.loads(text)["dump"]["end"]
    assert (end["x"], end["z"], end["angle"]) == (5.580, 3.518, -1.404)
