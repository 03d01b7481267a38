"""Sheet fields: every number spec is consistent, and the reader refuses what cannot be meant."""

from __future__ import annotations

import pytest

from excavator_pin import sheet
from excavator_pin.sheetfields import CYLINDER_FIELDS, INTEGER_FIELDS, NUMBERS, SheetError, SheetReader


def test_every_spec_has_a_range_that_its_hint_does_not_cover():
    """The hint of a unit mistake never fires inside the field's plausible range (else a right value is refused)."""
    specs = [(t, k, sp) for t, keys in NUMBERS.items() for k, sp in keys.items()]
    specs += [("cylinders", k, sp) for k, sp in CYLINDER_FIELDS.items()]
    for table, key, (required, _unit, lo, hi, hint) in specs:
        assert isinstance(required, bool) and 0 < lo < hi, (table, key)
        if hint is not None:
            inside = [lo + (hi - lo) * f for f in (0.0, 0.25, 0.5, 0.75, 1.0)]
            assert not any(hint[0](v) for v in inside[1:-1]), (table, key)
    assert all(t in NUMBERS or t == "cylinders" for t, _ in INTEGER_FIELDS)


def test_reader_checks_numbers_and_names_file_table_key():
    r = SheetReader("m.toml")
    spec = NUMBERS["hydraulics"]["pump_count"]
    assert r.number("hydraulics", "pump_count", 2, spec) == 2.0
    for v, msg in (
        (True, "expected a whole number"),
        (2.5, "expected a whole number"),
        (-1, "expected a positive whole number, got -1$"),  # no empty unit "()" for a count
    ):
        with pytest.raises(SheetError, match=rf"m\.toml: \[hydraulics\] pump_count: {msg}"):
            r.number("hydraulics", "pump_count", v, spec)
    with pytest.raises(SheetError, match=r"\[cylinders\] boom\.count: expected a positive whole number, got 0$"):
        r.number("cylinders", "count", 0, CYLINDER_FIELDS["count"], name="boom.count")
    with pytest.raises(SheetError, match=r"\[swing\] torque: expected a positive number \(N m\), got -1$"):
        r.number("swing", "torque", -1.0, NUMBERS["swing"]["torque"])
    with pytest.raises(SheetError, match=r"\[swing\] speed: 30 rad/s looks like rpm"):
        r.number("swing", "speed", 30.0, NUMBERS["swing"]["speed"])
    with pytest.raises(SheetError, match=r"outside the plausible range 0\.2 \.\. 2\.5 rad/s"):
        r.number("swing", "speed", 0.1, NUMBERS["swing"]["speed"])
    with pytest.raises(SheetError, match=r"\[pins\] Q: .* look like mm"):
        r.point("pins", "Q", [-800.0, 150.0], 2)
    with pytest.raises(SheetError, match=r"\[bucket\]: unknown keys \['colour'\]"):
        r.numbers({"bucket": {"capacity": 1.0, "width": 1.2, "colour": "red"}}, "bucket")


def test_sheet_re_exports_the_fields():
    assert sheet.SheetError is SheetError and sheet.PIN_POINTS and sheet.BODIES
