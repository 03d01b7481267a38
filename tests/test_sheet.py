"""Machine sheets: bad sheets refused with the fix, the one reach figure, file errors."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

import excavator_pin as ep
from excavator_pin.sheet import SheetError, read_sheet

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
SHEETS = ROOT / "docs" / "sheets"


def _sheet_dict(path: Path) -> dict:
    return tomllib.loads(path.read_text())


# ---- bad sheets -----------------------------------------------------------------
def _base() -> dict:
    return _sheet_dict(SHEETS / "excavator_20t.toml")


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        (("working_range", "boom_length"), 5700.0, r"\[working_range\] boom_length: 5700 m looks like mm: give 5\.7 m"),
        (("hydraulics", "relief_pressure"), 343.0, r"\[hydraulics\] relief_pressure: 343 Pa looks like bar"),
        (("hydraulics", "relief_pressure"), 34.3, r"looks like MPa"),
        (("hydraulics", "engine_power"), 110.0, r"\[hydraulics\] engine_power: 110 W looks like kW: give 110000 W"),
        (("hydraulics", "pump_flow"), 216.0, r"looks like L/min: give 0\.0036 m3/s"),
        (("swing", "speed"), 11.5, r"\[swing\] speed: 11\.5 rad/s looks like rpm: give 1\.204 rad/s"),
        (("swing", "torque"), 65.0, r"looks like kN m"),
        (("machine", "operating_mass"), 20.5, r"looks like t: give 20500 kg"),
        (("bucket", "capacity"), 900.0, r"looks like litres"),
        (("cylinders", "arm"), {"bore": 135, "rod": 95, "count": 1}, r"\[cylinders\] arm\.bore: 135 m looks like mm"),
        (("cylinders", "arm"), {"bore": 0.135, "rod": 0.14, "count": 1}, r"arm\.rod: rod 0\.14 m must be smaller"),
        (("cylinders", "arm"), {"bore": 0.135, "rod": 0.095}, r"\[cylinders\] arm\.count: missing"),
        (
            ("working_range", "max_digging_reach_at_ground"),
            7.5,
            r"max_digging_reach_at_ground: 7\.5 m is shorter than the boom and arm",
        ),
        (("working_range", "max_digging_reach_at_ground"), 21.0, r"more than boom \+ arm \+ bucket can give"),
        (("working_range", "max_digging_reach"), 9.9, r"give exactly one of max_digging_reach .* got both"),
        (("working_range", "max_dumping_height"), 9.8, r"is not below the cutting height"),
        (("working_range", "max_digging_depth"), 10.0, r"is not below the reach"),
        (("bucket", "capacity"), 5.0, r"m3 per t of operating mass"),
        (("bucket", "colour"), "red", r"\[bucket\]: unknown keys \['colour'\]"),
        (("pins",), {"C": [2.9, 0.0]}, r"\[pins\] C: B and C are"),
        (("pins",), {"Q": [-800.0, 150.0]}, r"\[pins\] Q: .* look like mm"),
        (("pins",), {"passive_limits": {"knee": [0, 1]}}, r"unknown joints \['knee'\]"),
        (("masses",), {"boom": {"mass": 2000.0}}, r"\[masses\] boom: expected \{ mass"),
        (("masses",), {"stick": {"mass": 1.0, "com": [0, 0, 0], "inertia": [1, 1, 1, 0]}}, r"unknown links"),
        (("machine", "name"), "my digger", r"\[machine\] name: expected a name"),
        (("extra",), {}, r"unknown tables \['extra'\]"),
    ],
)
def test_bad_sheets_are_refused_with_the_fix(path, value, match):
    raw = _base()
    table = raw
    for k in path[:-1]:
        table = table[k]
    table[path[-1]] = value
    with pytest.raises(SheetError, match=match):
        read_sheet(raw)


def test_a_sheet_gives_one_reach():
    raw = _base()
    del raw["working_range"]["max_digging_reach_at_ground"]
    with pytest.raises(SheetError, match=r"\[working_range\] max_digging_reach: give exactly one .* got neither"):
        read_sheet(raw)
    raw["working_range"]["max_digging_reach"] = 9.9
    sheet = read_sheet(raw)
    assert not sheet.reach_at_ground and sheet.figure_keys[0] == "max_digging_reach" and sheet.targets[0] == 9.9
    assert read_sheet(_base()).figure_keys[0] == "max_digging_reach_at_ground"


def test_sheet_file_errors_name_the_file(tmp_path):
    with pytest.raises(SheetError, match="sheet not found"):
        read_sheet(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[machine]\nname = \n")
    with pytest.raises(SheetError, match=r"bad\.toml: invalid TOML"):
        read_sheet(bad)
    text = (SHEETS / "excavator_3t.toml").read_text().replace("max_digging_depth = 2.95\n", "")
    bad.write_text(text)
    with pytest.raises(SheetError, match=r"bad\.toml: \[working_range\] max_digging_depth: missing"):
        read_sheet(bad)
    assert isinstance(SheetError("x"), ep.ExcavatorPinError)
