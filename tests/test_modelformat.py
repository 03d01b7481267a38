"""The model format's tables: a consistent topology and roles, and the shipped models' files within the keys."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from excavator_pin import specs
from excavator_pin.modelformat import CYLINDER_NAMES, FRAME_DEFAULTS, FRAME_ROLES, LOOP_KEYS, MACHINE_KEYS, TOPOLOGY

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

MODELS = Path(__file__).resolve().parent.parent / "models"


def test_topology_is_a_tree_rooted_at_the_swing():
    roots = [role for role, parent in TOPOLOGY.items() if parent is None]
    assert roots == ["swing"]
    for role in TOPOLOGY:  # every chain of parents ends at the root without a cycle
        seen = set()
        while role is not None:
            assert role not in seen
            seen.add(role)
            role = TOPOLOGY[role]
    assert {f"{c}_cylinder" for c in CYLINDER_NAMES} <= set(TOPOLOGY)
    assert set(FRAME_DEFAULTS) == set(FRAME_ROLES)
    assert set(MACHINE_KEYS["roles"]) == set(TOPOLOGY) | set(FRAME_ROLES)


@pytest.mark.parametrize("folder", sorted(p for p in MODELS.iterdir() if (p / "machine.toml").is_file()))
def test_shipped_model_files_use_only_the_known_tables_and_keys(folder):
    machine = tomllib.loads((folder / "machine.toml").read_text())
    for table, value in machine.items():
        assert table in MACHINE_KEYS, table
        for entry in value if isinstance(value, list) else [value]:
            assert set(entry) <= set(MACHINE_KEYS[table]), (table, set(entry) - set(MACHINE_KEYS[table]))
    loops = tomllib.loads((folder / machine["machine"].get("loops", "loops.toml")).read_text())
    assert set(loops) <= set(LOOP_KEYS)
    assert set(loops.get("closure", {})) <= set(LOOP_KEYS["closure"])
    for entry in loops.get("loop", []):
        assert set(entry) <= set(LOOP_KEYS["loop"])


def test_specs_re_exports_the_format_names():
    assert specs.TOPOLOGY is TOPOLOGY and specs.MACHINE_KEYS is MACHINE_KEYS and specs.LOOP_KEYS is LOOP_KEYS
