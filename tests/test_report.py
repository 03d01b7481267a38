"""Figures of a planned cycle (excavator_pin.report): the energy figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from excavator_pin.cycle import plan_cycle
from excavator_pin.energy import cycle_energy
from excavator_pin.report import ENERGY_TERMS, plot_cycle, plot_energy

SCRIPT = Path(__file__).resolve().parents[1] / "models" / "excavator_30t" / "cycle.toml"


@pytest.fixture(scope="module")
def planned(model):
    return plan_cycle(model, None, "min-torque")


@pytest.fixture(scope="module")
def failed(model, tmp_path_factory):
    """The default script with a lift clearance its start pose cannot meet: the lift fails at once."""
    text = SCRIPT.read_text().replace("[dump]", "[lift.constraints]\nclearance = 5.0\n\n[dump]", 1)
    path = tmp_path_factory.mktemp("script") / "failing.toml"
    path.write_text(text)
    r = plan_cycle(model, path, "min-torque")
    assert not r.success
    return r


def _red_top(png: Path) -> float:
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    top = img[: img.shape[0] // 25]
    return float(np.mean((abs(top[..., 0] - 0xC0) < 12) & (top[..., 1] < 20) & (top[..., 2] < 20)))


def test_energy_figure_written_with_the_others(model, planned, failed, tmp_path):
    good = plot_cycle(model, planned, tmp_path / "good")
    assert [p.name for p in good][-1] == "energy.png"
    png = tmp_path / "good" / "energy.png"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert _red_top(png) < 0.01
    # a failed plan's energy figure carries the red banner, like the other figures
    plot_cycle(model, failed, tmp_path / "bad")
    assert _red_top(tmp_path / "bad" / "energy.png") > 0.3


def test_energy_figure_bars_close_on_the_bookkeeping(model, planned):
    """The cycle's stacked bar (work + every loss) is the engine energy of energy.cycle_energy, to round-off."""
    import matplotlib.pyplot as plt

    fig, ax = plot_energy(model, planned)
    labels = {lab for _, lab, _ in ENERGY_TERMS}
    bars = [c for c in fig.axes[1].containers if c.get_label().removeprefix("_negative ") in labels]
    assert len(bars) >= len(ENERGY_TERMS)
    stack = sum(c.datavalues[-1] for c in bars)  # the last bar of each stack is the cycle's
    ref = cycle_energy(model, planned)
    assert stack * 1e3 == pytest.approx(ref.engine, rel=1e-6)
    # the time axis spans the cycle
    assert ax.get_xlim()[1] >= planned.duration
    plt.close(fig)


def test_pressure_figure_has_the_swing_port_under_its_relief(model, planned):
    """The swing panel (a swing relief violation has to be visible): the circuit's high-port pressure is the
    motor's torque over V plus a non-negative back-pressure and friction term, and stays under the swing relief
    in a plan that passed the dense re-check; Table 1's is |tau_swing| / V under the torque limit."""
    from excavator_pin.report import _cycle_arrays, _hydraulic_limits, _swing_pressure

    d = _cycle_arrays(planned)
    hl = _hydraulic_limits(model, planned)
    assert hl["model"] == "circuit" and planned.success
    from excavator_pin.circuitspec import circuit_spec

    spec = circuit_spec(model)
    p = _swing_pressure(model, d, hl)
    w = d["qa_dot"][:, 0]
    motor = d["tau_a"][:, 0] + spec.swing_coulomb * np.tanh(w / 0.02) + spec.swing_viscous * w  # torque + friction
    V = model.swing.volume_per_radian
    assert p.shape == w.shape and np.all(p >= spec.return_pressure - 1.0)
    excess = p - np.abs(motor) / V  # the return line's back-pressure: at least the tank line's, a few bar
    assert np.all(excess >= spec.return_pressure - 1e3) and np.max(excess) < 0.1 * hl["swing_limit"]
    assert np.max(p) <= hl["swing_limit"] * (1 + 1e-3)
    torque_only = np.abs(d["tau_a"][:, 0]) / V
    table1 = {"model": "table1", "swing_limit": model.swing.max_torque / model.swing.volume_per_radian}
    assert np.array_equal(_swing_pressure(model, d, table1), torque_only)
