"""Figures and comparison tables (matplotlib, PNG). Imported only by the CLI and examples.

Forces are plotted in kN, time in s; phase intervals are shaded.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import ExcavatorPinError

__all__ = ["force_errors", "plot_cycle", "plot_energy", "plot_force_comparison"]

PHASE_COLORS = {"dig": "#c8a165", "lift": "#9ecae1", "dump": "#a1d99b", "return": "#dddddd"}
CYLINDERS = ("boom", "arm", "bucket")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _shade_phases(ax, t: np.ndarray, phase: np.ndarray | None) -> None:
    if phase is None:
        return
    starts = np.flatnonzero(np.concatenate([[True], phase[1:] != phase[:-1]]))
    ends = [*starts[1:].tolist(), len(t) - 1]
    seen = set()
    for a, b in zip(starts, ends):
        ph = phase[a]
        ax.axvspan(
            t[a], t[b], color=PHASE_COLORS.get(ph, "#eeeeee"), alpha=0.35, lw=0, label=None if ph in seen else ph
        )
        seen.add(ph)


def plot_force_comparison(
    t: np.ndarray,
    measured: np.ndarray,
    predicted: np.ndarray,
    phase: np.ndarray | None,
    out_dir: str | Path,
    *,
    labels: tuple[str, str] = ("measured (from pressures)", "simulated (dynamics + soil model)"),
    title: str = "",
) -> list[Path]:
    """One PNG per cylinder: measured and predicted force over time (paper Fig. 10-12).

    Args:
        t: (N,) time (s).
        measured, predicted: (N, 3) cylinder forces (N).
        phase: (N,) phase labels or None.
        out_dir: folder for ``<cylinder>_force.png``.
        labels: legend entries.
        title: figure title prefix.

    Returns:
        The written paths.
    """
    plt = _pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, name in enumerate(CYLINDERS):
        fig, ax = plt.subplots(figsize=(10, 3.6), dpi=110)
        _shade_phases(ax, t, phase)
        ax.plot(t, measured[:, i] / 1e3, color="tab:blue", lw=1.0, label=labels[0])
        ax.plot(t, predicted[:, i] / 1e3, color="tab:red", lw=1.2, ls="--", label=labels[1])
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"{name} cylinder force (kN)")
        ax.set_title(f"{title}{name} cylinder".strip())
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, ncol=3)
        fig.tight_layout()
        path = out_dir / f"{name}_force.png"
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths


def force_errors(measured: np.ndarray, predicted: np.ndarray, phase: np.ndarray | None) -> dict:
    """RMS and relative RMS force errors per cylinder, overall, per phase and per dig cycle (N)."""
    if measured.shape != predicted.shape:
        raise ExcavatorPinError(f"shapes differ: {measured.shape} vs {predicted.shape}")

    def stats(mask) -> dict:
        e = predicted[mask] - measured[mask]
        rms = np.sqrt(np.mean(e**2, axis=0))
        ref = np.sqrt(np.mean(measured[mask] ** 2, axis=0))
        return {
            c: {"rms_N": float(rms[i]), "relative_rms": float(rms[i] / ref[i]) if ref[i] > 0 else None}
            for i, c in enumerate(CYLINDERS)
        }

    out = {"all": stats(np.ones(len(measured), dtype=bool)), "units": "N"}
    if phase is not None:
        out["phases"] = {ph: stats(phase == ph) for ph in np.unique(phase.astype(str))}
        mask = phase == "dig"
        edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
        out["dig_cycles"] = []
        for a, b in zip(edges[::2], edges[1::2]):
            m = np.zeros(len(measured), dtype=bool)
            m[a:b] = True
            out["dig_cycles"].append({"rows": [int(a), int(b)], **stats(m)})
    return out


def _cycle_arrays(result) -> dict:
    keys = ("qa", "qa_dot", "tau_a", "p_head", "p_rod", "flow", "power_total")
    out = {k: [] for k in (*keys, "t", "phase", "pump_pressure", "pump_flow")}
    t0 = 0.0
    for p in result.phases:
        out["t"].append(t0 + p.t)
        out["phase"].append(np.array([p.phase] * len(p.t), dtype=object))
        for k in keys:
            out[k].append(getattr(p, k))
        for k in ("pump_pressure", "pump_flow"):
            a = np.asarray(getattr(p, k, None) if getattr(p, k, None) is not None else np.zeros((len(p.t), 0)))
            out[k].append(a.reshape(len(p.t), -1))
        t0 += p.tf
    if len({a.shape[1] for a in out["pump_pressure"]}) > 1:  # pumps in some phases only: none drawn
        out["pump_pressure"] = out["pump_flow"] = [np.zeros((len(a), 0)) for a in out["pump_pressure"]]
    return {k: np.concatenate(v) for k, v in out.items()}


def _hydraulic_limits(model, result) -> dict:
    """The limits drawn on the pressure, flow and power figures: the hydraulic model the plan used.

    Table 1 (or a result that does not say): the relief pressure, Q max and the power limit of
    ``[hydraulics]``. The circuit (every phase planned through it): the port relief on each chamber,
    the main relief (on inlet + LS margin), each pump's flow and the pumps' hydraulic power at the
    torque limit, at the work mode.
    """
    h = model.hydraulics
    kinds = {getattr(p, "hydraulics", "") or "table1" for p in result.phases}
    modes = {getattr(p, "work_mode", "") or "power" for p in result.phases}
    if kinds != {"circuit"} or len(modes) != 1:
        return {
            "model": "table1",
            "legend": "Table 1",
            "relief": h.relief_pressure,
            "relief_label": "relief",
            "flow": h.max_total_flow,
            "power": h.power_limit,
            "swing_limit": model.swing.max_torque / model.swing.volume_per_radian,
            "swing_limit_label": "swing torque limit / V",
        }
    from .circuitspec import circuit_spec

    spec = circuit_spec(model)
    mode = modes.pop()
    return {
        "model": "circuit",
        "legend": f"circuit, {mode} mode",
        "relief": spec.port_relief,
        "relief_label": "port relief",
        "main_relief": spec.main_relief,
        "pump_flow": spec.pump_flow_max(mode),
        "flow": spec.pump_count * spec.pump_flow_max(mode),
        "power": spec.hydraulic_power_limit(mode),
        "mode": mode,
        "swing_limit": spec.swing_relief,
        "swing_limit_label": "swing relief",
    }


def _swing_pressure(model, d: dict, hl: dict) -> np.ndarray:
    """The swing motor's high-port pressure over the cycle (Pa, (M,)): the circuit's (back-pressure + the motor's
    torque with its friction over V) for a circuit plan, ``|tau_swing| / V`` for Table 1."""
    if hl["model"] == "circuit":
        from .circuit import circuit_state

        return circuit_state(model, d["tau_a"], d["qa_dot"], hl["mode"], d["qa"]).swing_high
    from .hydraulics import swing_pressure

    return swing_pressure(model, d["tau_a"][:, 0])


#: relative tolerance of a limit exceedance drawn on the figures (the planner's dense re-check tolerance)
EXCEED_TOL = 1e-3


def _banner(fig, result) -> None:
    """A red banner across the top of a figure of a failed plan, naming what failed."""
    if result.success:
        return
    bad = [p for p in result.phases if not p.success]
    text = f"FAILED PLAN ({len(bad)} of {len(result.phases)} phases) - not a valid trajectory: " + "; ".join(
        f"{p.phase}: {p.message}" for p in bad
    )
    if len(text) > 150:  # one line; the full messages are in result.json and the CLI output
        text = text[:147] + "..."
    fig.text(
        0.5,
        0.995,
        text,
        ha="center",
        va="top",
        fontsize=8,
        color="white",
        bbox={"facecolor": "#c00000", "edgecolor": "#c00000", "boxstyle": "square,pad=0.4"},
    )


def _mark_failed_phases(ax, result) -> None:
    """Hatch the time intervals of failed phases and mark each one's worst violation (vertical red line)."""
    t0 = 0.0
    for p in result.phases:
        if not p.success:
            ax.axvspan(t0, t0 + p.tf, facecolor="none", edgecolor="#c00000", hatch="//", lw=0, alpha=0.5)
            for name, ratio in (p.constraint_ratios or {}).items():
                w = (p.worst or {}).get(name)
                if ratio is not None and not ratio <= 1.0 + EXCEED_TOL and w and w[0] is not None:
                    ax.axvline(t0 + float(w[0]), color="#c00000", lw=1.0, ls="-")
        t0 += p.tf


def _mark_exceeding(ax, t: np.ndarray, y: np.ndarray, upper=None, lower=None, label: bool = False) -> int:
    """Red crosses where ``y`` is above ``upper`` or below ``lower`` (beyond EXCEED_TOL); returns the count."""
    bad = np.zeros(len(y), dtype=bool)
    if upper is not None:
        bad |= y > upper + EXCEED_TOL * abs(upper)
    if lower is not None:
        bad |= y < lower - EXCEED_TOL * abs(lower)
    if np.any(bad):
        ax.plot(t[bad], y[bad], "x", color="#c00000", ms=5, mew=1.4, label="over the limit" if label else None)
    return int(np.sum(bad))


def plot_cycle(model, result, out_dir: str | Path, *, operator=None) -> list[Path]:
    """Figures of a planned cycle (paper Figs. 13-14 and the limits), PNG.

    Writes ``displacement.png`` (cylinder strokes and swing angle over time,
    optimal vs the operator's when ``operator`` = (t, qa) or (t, qa, tau_a) is
    given), ``forces.png`` (cylinder forces and swing torque, with their
    capacities, and the operator's measured efforts when given),
    ``pressures.png`` (head / rod pressures with the relief line, the swing motor's high port with the
    swing relief, and with the circuit the pump pressures),
    ``flow_power.png`` (total pump flow and hydraulic power with their limits) and
    ``energy.png`` (engine, hydraulic and mechanical power over time through the
    circuit model, and where the engine energy of each phase and of the cycle goes:
    work and each loss, regenerated energy beside it; :func:`plot_energy`).
    Phase intervals are shaded.

    A failed plan says so on every figure: a red banner naming the failed
    phases and their messages, "FAILED" in the title, the curves labelled
    "planned (FAILED)" instead of "optimal", failed phases hatched with a red
    line at each one's worst violation. On every figure, samples beyond a
    drawn limit (by more than 0.1 %) are marked with red crosses.
    """
    plt = _pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    d = _cycle_arrays(result)
    t, ph = d["t"], d["phase"]
    paths = []
    names = ("swing", "boom", "arm", "bucket")
    ok = result.success
    label = "optimal" if ok else "planned (FAILED)"
    head = result.mode if ok else f"FAILED {result.mode} plan"

    def save(fig, name, axes):
        for ax in np.atleast_1d(axes):
            _mark_failed_phases(ax, result)
        fig.tight_layout(rect=(0, 0, 1, 0.97 if ok else 0.93))
        _banner(fig, result)
        path = out_dir / name
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)

    fig, axes = plt.subplots(4, 1, figsize=(10, 9), dpi=100, sharex=True)
    for i, ax in enumerate(axes):
        _shade_phases(ax, t, ph)
        scale, unit = (180 / np.pi, "deg") if i == 0 else (1e3, "mm")
        ax.plot(t, d["qa"][:, i] * scale, color="tab:red", lw=1.4, label=label)
        if operator is not None:
            ax.plot(operator[0], operator[1][:, i] * scale, color="tab:blue", lw=1.0, label="operator")
        ax.set_ylabel(f"{names[i]} ({unit})")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=6)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(
        f"{head}: swing angle and cylinder displacements", color="black" if ok else "#c00000", y=0.98 if ok else 0.95
    )
    save(fig, "displacement.png", axes)

    P = model.hydraulics.relief_pressure
    hl = _hydraulic_limits(model, result)
    fig, axes = plt.subplots(4, 1, figsize=(10, 9), dpi=100, sharex=True)
    for i, ax in enumerate(axes):
        _shade_phases(ax, t, ph)
        if operator is not None and len(operator) > 2:
            ax.plot(operator[0], operator[2][:, i] / 1e3, color="tab:blue", lw=0.8, label="operator")
        if i == 0:
            ax.plot(t, d["tau_a"][:, 0] / 1e3, color="tab:red", label=label)
            lim = model.swing.max_torque / 1e3
            ax.set_ylabel("swing torque (kN m)")
            ax.axhline(lim, color="k", ls=":", lw=1)
            ax.axhline(-lim, color="k", ls=":", lw=1)
            _mark_exceeding(ax, t, d["tau_a"][:, 0] / 1e3, lim, -lim)
        else:
            c = model.cylinders[i - 1]
            ax.plot(t, d["tau_a"][:, i] / 1e3, color="tab:red", label=label)
            push, pull = c.head_area * P / 1e3, -c.rod_area * P / 1e3
            ax.axhline(push, color="k", ls=":", lw=1, label="relief, push")
            ax.axhline(pull, color="k", ls="--", lw=1, label="relief, pull")
            _mark_exceeding(ax, t, d["tau_a"][:, i] / 1e3, push, pull, label=i == 1)
            ax.set_ylabel(f"{c.name} force (kN)")
        ax.grid(alpha=0.3)
    axes[1].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(
        f"{head}: actuator efforts (dotted: limits)", color="black" if ok else "#c00000", y=0.98 if ok else 0.95
    )
    save(fig, "forces.png", axes)

    npump = d["pump_pressure"].shape[1] if hl["model"] == "circuit" else 0
    fig, axes = plt.subplots(4 + bool(npump), 1, figsize=(10, 9 + 2 * bool(npump)), dpi=100, sharex=True)
    Pl = hl["relief"]
    for i, ax in enumerate(axes[:3]):
        _shade_phases(ax, t, ph)
        ax.plot(t, d["p_head"][:, i] / 1e6, color="tab:red", label="head")
        ax.plot(t, d["p_rod"][:, i] / 1e6, color="tab:purple", label="rod")
        ax.axhline(Pl / 1e6, color="k", ls=":", lw=1, label=hl["relief_label"])
        n = _mark_exceeding(ax, t, d["p_head"][:, i] / 1e6, Pl / 1e6, label=i == 0)
        _mark_exceeding(ax, t, d["p_rod"][:, i] / 1e6, Pl / 1e6, label=i == 0 and n == 0)
        ax.set_ylabel(f"{model.cylinders[i].name} (MPa)")
        ax.grid(alpha=0.3)
    ax = axes[3]
    _shade_phases(ax, t, ph)
    p_swing = _swing_pressure(model, d, hl) / 1e6
    ax.plot(t, p_swing, color="tab:red", label="high port")
    ax.axhline(hl["swing_limit"] / 1e6, color="k", ls=":", lw=1, label=hl["swing_limit_label"])
    _mark_exceeding(ax, t, p_swing, hl["swing_limit"] / 1e6)
    ax.set_ylabel("swing (MPa)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    if npump:
        ax = axes[4]
        _shade_phases(ax, t, ph)
        for j in range(npump):
            ax.plot(t, d["pump_pressure"][:, j] / 1e6, lw=1.0, label=f"pump {j + 1}")
        ax.axhline(hl["main_relief"] / 1e6, color="k", ls="--", lw=1, label="main relief")
        ax.set_ylabel("pumps (MPa)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, ncol=3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=4)
    axes[-1].set_xlabel("time (s)")
    what = (
        "chamber pressures (circuit, back-pressure and friction)"
        if hl["model"] == "circuit"
        else "cylinder pressures (Table 1: the unloaded side at 0 Pa)"
    )
    fig.suptitle(f"{head}: {what}, {hl['legend']}", color="black" if ok else "#c00000", y=0.98 if ok else 0.95)
    save(fig, "pressures.png", axes)

    fig, axes = plt.subplots(2, 1, figsize=(10, 5.5), dpi=100, sharex=True)
    _shade_phases(axes[0], t, ph)
    qmax = hl["flow"] * 6e4
    total = d["flow"].sum(axis=1) * 6e4
    axes[0].plot(t, total, color="tab:red", label="total pump flow")
    for i in range(4):
        axes[0].plot(t, d["flow"][:, i] * 6e4, lw=0.8, label=names[i])
    axes[0].axhline(qmax, color="k", ls=":", lw=1, label="Q max" if npump == 0 else "Q max, all pumps")
    if npump:
        for j in range(npump):
            axes[0].plot(t, d["pump_flow"][:, j] * 6e4, lw=0.8, ls="--", label=f"pump {j + 1}")
        axes[0].axhline(hl["pump_flow"] * 6e4, color="k", ls="-.", lw=1, label="Q max, one pump")
        _mark_exceeding(axes[0], t, d["pump_flow"].max(axis=1) * 6e4, hl["pump_flow"] * 6e4)
    _mark_exceeding(axes[0], t, total, qmax, label=True)
    axes[0].set_ylabel("flow (L/min)")
    axes[0].set_ylim(0.0, max(1.45 * qmax, 1.1 * float(np.max(total, initial=0.0))))  # room for the legend
    axes[0].legend(loc="upper right", fontsize=7, ncol=7)
    _shade_phases(axes[1], t, ph)
    wmax = hl["power"] / 1e3
    axes[1].plot(t, d["power_total"] / 1e3, color="tab:red")
    axes[1].axhline(wmax, color="k", ls=":", lw=1)
    _mark_exceeding(axes[1], t, d["power_total"] / 1e3, wmax)
    axes[1].set_ylabel("pump power sum p Q (kW)" if npump else "hydraulic power (kW)")
    axes[1].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(
        f"{head}: pump flow and power (dotted: limits), {hl['legend']}",
        color="black" if ok else "#c00000",
        y=0.98 if ok else 0.95,
    )
    save(fig, "flow_power.png", axes)
    fig, time_ax = plot_energy(model, result)
    save(fig, "energy.png", [time_ax])
    return paths


#: the energy figure's stacked terms: (key of energy.power_terms, label, colour)
ENERGY_TERMS = (
    ("work", "work on the mechanism", "#2ca02c"),
    ("compensators", "throttling: LS compensators", "#d62728"),
    ("meter_out", "throttling: meter-out", "#ff7f0e"),
    ("regeneration_path", "throttling: regeneration path", "#e377c2"),
    ("swing_return", "throttling: swing return", "#bcbd22"),
    ("pump", "pump losses", "#8c564b"),
    ("friction", "friction", "#9467bd"),
    ("swing_leakage", "swing motor leakage", "#17becf"),
    ("relief", "relief (swing brake)", "#7f7f7f"),
)


def plot_energy(model, result, mode: str | None = None):
    """The energy figure of a planned cycle (not saved; :func:`plot_cycle` writes it as ``energy.png``).

    Top: engine (pump shaft), hydraulic and mechanical power (kW) over time, phases shaded. Bottom: per
    phase and for the cycle, the engine energy (kJ) stacked by where it goes (work, then each loss of
    :data:`ENERGY_TERMS`; negative work, the load lowered, below zero) and the regenerated energy as a
    hatched bar beside it. Every term through the circuit model (:func:`excavator_pin.energy.power_terms`),
    at ``mode`` (default: the result's recorded energy mode, else power).

    Returns:
        ``(figure, time axis)``.
    """
    from .energy import power_terms

    plt = _pyplot()
    mode = mode or (result.energy or {}).get("mode") or "power"
    ok = result.success
    head = result.mode if ok else f"FAILED {result.mode} plan"
    t0, ts, P, phases, E = 0.0, [], [], [], []
    for p in result.phases:
        terms = power_terms(model, p.tau_a, p.qa_dot, p.qa, mode)
        ts.append(t0 + p.t)
        P.append(terms)
        phases.append(p.phase)
        E.append({k: float(np.trapezoid(x, p.t)) for k, x in terms.items()})
        t0 += p.tf
    t = np.concatenate(ts)
    ph = np.concatenate([np.array([n] * len(x), dtype=object) for n, x in zip(phases, ts)])
    cat = {k: np.concatenate([d[k] for d in P]) for k in P[0]}
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(10, 8), dpi=100, gridspec_kw={"height_ratios": [1.0, 1.1]})
    _shade_phases(ax, t, ph)
    ax.plot(t, cat["engine"] / 1e3, color="k", lw=1.4, label="engine (pump shaft)")
    ax.plot(t, cat["hydraulic"] / 1e3, color="tab:red", lw=1.0, label="hydraulic (pumps' output)")
    ax.plot(t, cat["work"] / 1e3, color="#2ca02c", lw=1.0, label="mechanical (work rate)")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("power (kW)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8, ncol=4)
    cycle = {k: sum(e[k] for e in E) for k in E[0]}
    groups = [*phases, "cycle"]
    values = [*E, cycle]
    x = np.arange(len(groups))
    w = 0.38
    for k, (key, lab, col) in enumerate(ENERGY_TERMS):
        vals = np.array([v[key] for v in values]) / 1e3
        pos_b = np.array([sum(max(v[kk], 0.0) for kk, _, _ in ENERGY_TERMS[:k]) for v in values]) / 1e3
        neg_b = np.array([sum(min(v[kk], 0.0) for kk, _, _ in ENERGY_TERMS[:k]) for v in values]) / 1e3
        bx.bar(x - w / 2, np.where(vals >= 0, vals, 0.0), w, bottom=pos_b, color=col, label=lab)
        if np.any(vals < 0):
            bx.bar(
                x - w / 2,
                np.where(vals < 0, vals, 0.0),
                w,
                bottom=neg_b,
                color=col,
                hatch="..",
                edgecolor="w",
                label=f"_negative {lab}",  # (a leading underscore: not in the legend)
            )
    bx.bar(
        x + w / 2,
        [v["regenerated"] / 1e3 for v in values],
        w,
        color="#1f77b4",
        hatch="//",
        edgecolor="w",
        label="regenerated (returned to the inlets)",
    )
    tops = [sum(max(v[k], 0.0) for k, _, _ in ENERGY_TERMS) / 1e3 for v in values]
    for xi, v, top in zip(x, values, tops):
        bx.text(xi - w / 2, top, f"engine\n{v['engine'] / 1e3:,.0f} kJ", ha="center", va="bottom", fontsize=7)
    bx.axhline(0.0, color="k", lw=0.5)
    bx.set_xticks(x, groups)
    bx.set_ylabel("energy (kJ)")
    bx.set_ylim(top=1.35 * max(tops))
    bx.grid(alpha=0.3, axis="y")
    bx.legend(loc="upper left", fontsize=7, ncol=2)
    fuel = (result.energy or {}).get("fuel_l")
    extra = f", fuel {fuel * 1e3:.0f} mL" if fuel is not None and ok else ""
    fig.suptitle(
        f"{head}: engine power and where the energy goes (circuit model, {mode} mode{extra})",
        color="black" if ok else "#c00000",
        y=0.98 if ok else 0.95,
    )
    return fig, ax
