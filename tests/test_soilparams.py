"""Soil parameters: admissible ranges with unit hints, the literature presets, soil files."""

from __future__ import annotations

import json
import math

import pytest

from excavator_pin import soil
from excavator_pin.soilparams import PRESETS, SoilError, SoilParameters, load_soil

R = math.radians


def test_parameters_outside_range_raise():
    with pytest.raises(SoilError, match="phi"):
        SoilParameters(0.1, R(75), 0.4, 1800, 0)
    with pytest.raises(SoilError, match="gamma"):
        SoilParameters(0.1, 0.5, 0.4, -5.0, 0)
    with pytest.raises(SoilError, match="c ="):
        SoilParameters(0.1, 0.5, 0.4, 1800, float("nan"))


def test_presets_are_sourced_values():
    assert PRESETS["dry_sand"].gamma == 1600 and PRESETS["dry_sand"].c == 0
    assert math.degrees(PRESETS["dry_sand"].phi) == pytest.approx(37)
    assert 28 <= math.degrees(PRESETS["loam"].phi) <= 30 and 10e3 <= PRESETS["loam"].c <= 15e3
    assert PRESETS["clay"].gamma == 1950 and 40e3 <= PRESETS["clay"].c <= 75e3


def test_load_soil(tmp_path):
    assert load_soil("clay") is PRESETS["clay"]
    path = tmp_path / "s.json"
    PRESETS["loam"].save(path, residual=1.0)
    assert load_soil(path) == PRESETS["loam"]
    path.write_text(json.dumps({"delta": 0.3, "phi": 0.5, "beta": 0.5, "gamma": 1800}))
    with pytest.raises(SoilError, match="'c' missing"):
        load_soil(path)
    with pytest.raises(SoilError, match="neither a preset"):
        load_soil("peat")


def test_soil_files_name_the_likely_unit(tmp_path, caplog):
    """Degrees, t/m3, a non-SI 'units' entry and unknown keys in a soil file (the new-user sweep)."""
    good = {"delta": 0.33, "phi": 0.51, "beta": 0.53, "gamma": 1850.0, "c": 12000.0}
    path = tmp_path / "s.json"
    for edit, pattern in (
        ({"phi": 29.0}, r"phi = 29.0 rad outside .* rad; it looks like degrees: 29 deg = 0.5061 rad"),
        ({"gamma": 1.85}, r"gamma = 1.85 kg/m3 outside .*looks like t/m3: 1.85 t/m3 = 1850 kg/m3"),
        ({"c": 12.0, "units": {"c": "kPa"}}, r"field 'units': \{'c': 'kPa'\}: the soil file is in SI units"),
        ({"units": "SI"}, r"field 'units': 'SI'"),
    ):
        path.write_text(json.dumps({**good, **edit}))
        with pytest.raises(SoilError, match=pattern) as info:
            load_soil(path)
        assert str(path) in str(info.value)
    path.write_text(json.dumps({**good, "cohesion_kpa": 12, "units": dict(SoilParameters.UNITS)}))
    with caplog.at_level("WARNING"):
        assert load_soil(path).c == 12000.0
    assert any("unknown keys ['cohesion_kpa'] ignored" in r.getMessage() for r in caplog.records)
    with pytest.raises(SoilError, match="did you mean 'loam'"):
        load_soil("Loam")
    with pytest.raises(SoilError, match="is a folder, expected a preset"):
        load_soil(tmp_path)


def test_soil_re_exports_the_parameters():
    """The old import path (excavator_pin.soil) gives the same objects."""
    assert soil.SoilParameters is SoilParameters and soil.PRESETS is PRESETS and soil.load_soil is load_soil
