"""The importer's written files: link names consistent with the conversion, loops.toml as the points given."""

from __future__ import annotations

import sys

import numpy as np

from excavator_pin import import_frames
from excavator_pin.import_frames import LOOP_LINKS
from excavator_pin.import_write import LINK_OF_ROLE, LOOP_LINK_PAIRS, write_loops
from excavator_pin.modelformat import LOOP_KEYS, TOPOLOGY

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def test_link_names_agree_with_the_conversion():
    assert set(LINK_OF_ROLE) == set(TOPOLOGY) and len(set(LINK_OF_ROLE.values())) == len(LINK_OF_ROLE)
    for name, pair in LOOP_LINK_PAIRS.items():  # each written cut is one the conversion recognises
        assert LOOP_LINKS[frozenset(pair)] == name
    assert import_frames.LINK_OF_ROLE is LINK_OF_ROLE


def test_loops_file_holds_the_points_in_the_plane(rng):
    points = {name: (rng.normal(size=2), rng.normal(size=2)) for name in LOOP_LINK_PAIRS}
    doc = tomllib.loads(write_loops(points))
    assert doc["closure"] == {"plane_link": "upper_structure", "plane_axes": [0, 2]}
    assert [lp["name"] for lp in doc["loop"]] == list(points)
    for lp in doc["loop"]:
        assert set(lp) == set(LOOP_KEYS["loop"])
        pa, pb = points[lp["name"]]
        assert (lp["link_a"], lp["link_b"]) == LOOP_LINK_PAIRS[lp["name"]]
        np.testing.assert_allclose(lp["point_a"], [pa[0], 0.0, pa[1]], rtol=0, atol=5.1e-10)  # 9 decimals (m)
        np.testing.assert_allclose(lp["point_b"], [pb[0], 0.0, pb[1]], rtol=0, atol=5.1e-10)  # 9 decimals (m)
