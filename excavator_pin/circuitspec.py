"""The hydraulic circuit's parameters: ``[hydraulics] model`` and the optional ``[circuit]`` table of ``machine.toml``.

``[hydraulics] model = "circuit"`` selects the steady-state circuit model of :mod:`excavator_pin.circuit`;
``"table1"`` (the default when absent) is the paper's Table-1 idealisation of
:mod:`excavator_pin.hydraulics`. Every ``[circuit]`` key is optional; a key not given takes the design-rule
default below, derived from the machine's other fields (SI units throughout: Pa, m^3/s, m^3/rev, rad/s,
N m, N, N s/m, g/kWh):

=============================  ================================================================================
key                            meaning; default (design rule)
=============================  ================================================================================
``engine_speed``               ``{power, heavy, economy}`` engine (= pump) speed of each work mode, rad/s;
                               2000 / 1900 / 1800 rpm (class values; Hyundai's P/S/E modes of a 30 t machine
                               are 2100 / 2000 / 1900 rpm)
``torque_fraction``            ``{power, heavy, economy}`` factor on the pump torque limit per mode; 1.0 / 0.95 / 0.85
``pump_torque_limit``          the pumps' shared input-torque limit (total horsepower control), N m; the engine's
                               ``engine_power`` less 5 % for fan and pilot pump, at the power-mode speed
``pump_displacement``          displacement of each main pump, m^3/rev; ``pump_flow`` at the power-mode speed
``pump_volumetric_efficiency`` 0.95
``pump_mechanical_efficiency`` 0.90 (hydro-mechanical)
``motor_volumetric_efficiency`` swing motor, 0.95 (so that one pump's flow gives ``[swing] max_speed``)
``ls_margin``                  pump pressure above the highest load pressure, Pa; 2.0e6 (Cat 374D: 1.96 MPa)
``port_relief``                overload relief of each cylinder port, Pa; 1.1 x the main relief
``return_pressure``            return-line pressure at zero flow, Pa; 0.3e6
``meter_out_loss``             outlet (meter-out spool + return line) pressure drop at one pump's flow, Pa; 0.7e6
                               (quadratic in the flow)
``pumps``                      ``{function = [pump numbers]}``: which pumps feed each function (confluence);
                               30 t class: boom_raise [1, 2], boom_lower [1], arm_in [1, 2], arm_out [1, 2],
                               bucket_curl [1, 2], bucket_dump [1], swing [2] (one pump: all [1])
``spool_flow``                 ``{function = m^3/s}``: largest flow of the function's valve sections; the rated
                               flow of its pumps
``regeneration``               ``{arm_in, boom_lower}``: share of the rod-side flow the regeneration valve
                               returns to the inlet side when the load overruns; arm_in 0.3, boom_lower 0.5
``regen_cutoff``               arm-in head pressure above which the arm regeneration closes, Pa; 0.3 x main relief
``regen_loss``                 pressure drop of the regeneration path, Pa; 0.5e6
``friction_coulomb``           ``[boom, arm, bucket]`` Coulomb friction of each cylinder function, N; 1 % of its
                               push force at the main relief
``friction_viscous``           ``[boom, arm, bucket]`` viscous friction, N s/m; 1.3e6 Pa s/m x head area (the
                               Stribeck set of a 1.9 t machine's Simscape model scaled by area)
``stribeck_ratio``             breakaway / Coulomb friction; 1.2
``stribeck_velocity``          breakaway velocity, m/s; 0.01
``swing_friction``             ``[Coulomb N m, viscous N m s]``; 8 % of the torque at swing relief (92 %
                               mechanical efficiency, the rule of ``[swing] relief_pressure``), 5 % of the
                               torque limit per max speed
``cushion_length``             end-of-stroke cushion zone, fraction of the stroke; 0.05
``cushion_factor``             outlet resistance factor added in the cushion zone; 20
``bsfc``                       brake-specific fuel consumption, g/kWh; 215 (a Tier 3 / Stage IIIA diesel near
                               rated load). Or a map: ``{ power_kW = [P_1, ...], g_kWh = [b_1, ...] }`` over the
                               engine's brake power (>= 2 points, increasing), or with ``speed_rpm = [n_1, ...]``
                               (>= 2, increasing) and ``g_kWh`` one row per speed, over power and speed; read by
                               :func:`excavator_pin.energy.bsfc_at` (piecewise linear, held beyond the ends)
``sharing``                    what the valves do when the functions ask for more flow than the pumps give
                               (:mod:`excavator_pin.flowsharing`): ``"priority"`` (pre-compensated valves, the
                               highest load slowing first, behind priority valves that serve ``priority``
                               first) or ``"proportional"`` (post-compensated flow sharing, all slow alike);
                               default ``"priority"``
``priority``                   with ``"priority"``: the functions served first, highest first, e.g.
                               ``["swing", "boom_raise"]``; an entry may be a list of functions of equal rank;
                               ``[]``: no priority valve; default ``["swing"]`` (the swing-priority valve of the
                               20-40 t class, e.g. Hyundai's R-9 main control valves: swing over arm in).
                               Boom priority (``"boom_raise"``, also in those valves) is not on by default: the
                               shipped default cycle's dig asks boom raise + arm in for more than the pumps give
                               in the simulation, and boom priority then stalls the arm (docs/circuit.md).
                               Refused with ``sharing = "proportional"``
=============================  ================================================================================

Functions: ``boom_raise`` (boom cylinder extends), ``boom_lower``, ``arm_in`` (arm cylinder extends),
``arm_out``, ``bucket_curl`` (bucket cylinder extends), ``bucket_dump``, ``swing`` (both directions).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import ModelError
from .fields import _read_toml
from .specs import MACHINE_KEYS, ExcavatorModel

__all__ = ["DEFAULT_PRIORITY", "FUNCTIONS", "MODES", "SHARING_RULES", "CircuitSpec", "circuit_spec", "hydraulics_model"]

#: The work modes, in order.
MODES = ("power", "heavy", "economy")
#: The hydraulic functions: each cylinder in both directions (extension first), then the swing.
FUNCTIONS = ("boom_raise", "boom_lower", "arm_in", "arm_out", "bucket_curl", "bucket_dump", "swing")
#: The keys of ``[circuit]`` (defined with the other tables' keys in :data:`excavator_pin.specs.MACHINE_KEYS`).
CIRCUIT_KEYS = MACHINE_KEYS["circuit"]
_RPM = 2 * math.pi / 60
_DEFAULT_SPEEDS = {"power": 2000 * _RPM, "heavy": 1900 * _RPM, "economy": 1800 * _RPM}
_DEFAULT_TORQUE = {"power": 1.0, "heavy": 0.95, "economy": 0.85}
#: The flow-sharing rules of ``sharing``; the default ranks of ``priority`` (the swing-priority valve).
SHARING_RULES = ("proportional", "priority")
DEFAULT_PRIORITY: tuple[tuple[str, ...], ...] = (("swing",),)
_PRESSURE = ("Pa", (("bar", 1e5), ("MPa", 1e6), ("psi", 6894.757)))
#: The SI unit of each numeric key (the part before a dot) and the units a value outside its range is often
#: given in by mistake (name, factor to SI), for the error messages.
_UNITS: dict[str, tuple[str, tuple[tuple[str, float], ...]]] = {
    "engine_speed": ("rad/s", (("rpm", 2 * math.pi / 60),)),
    "torque_fraction": ("", (("%", 0.01),)),
    "pump_torque_limit": ("N m", (("kN m", 1e3),)),
    "pump_displacement": ("m^3/rev", (("cm^3/rev", 1e-6), ("L/rev", 1e-3))),
    "pump_volumetric_efficiency": ("", (("%", 0.01),)),
    "pump_mechanical_efficiency": ("", (("%", 0.01),)),
    "motor_volumetric_efficiency": ("", (("%", 0.01),)),
    "ls_margin": _PRESSURE,
    "port_relief": _PRESSURE,
    "return_pressure": _PRESSURE,
    "meter_out_loss": _PRESSURE,
    "regen_cutoff": _PRESSURE,
    "regen_loss": _PRESSURE,
    "spool_flow": ("m^3/s", (("L/min", 1e-3 / 60), ("L/s", 1e-3))),
    "regeneration": ("", (("%", 0.01),)),
    "stribeck_velocity": ("m/s", (("mm/s", 1e-3),)),
    "cushion_length": ("of the stroke", (("%", 0.01),)),
    "bsfc": ("g/kWh", ()),
}


def _expected(key: str, v: Any, lo: float, hi: float) -> str:
    """'expected a number in lo .. hi UNIT, got v' and, if v fits the range in another unit, that unit."""
    unit, alternatives = _UNITS.get(key.split(".")[0].split("'")[0], ("(SI units)", ()))
    text = f"expected a number in {lo:g} .. {hi:g}{' ' + unit if unit else ''}, got {v!r}"
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        for name, f in alternatives:
            if lo <= v * f <= hi:
                return f"{text}; {v:g} looks like {name}: give {v * f:.6g}{' ' + unit if unit else ''}"
    return text


@dataclass(frozen=True)
class CircuitSpec:
    """The circuit's parameters (SI units); see the module docstring for each one's meaning and default.

    Attributes:
        model: ``"circuit"`` or ``"table1"``.
        engine_speed, torque_fraction: mode -> rad/s, mode -> factor.
        pump_count: main pumps; pump_torque_limit: N m (shared); pump_displacement: m^3/rev per pump.
        eta_v, eta_hm: pump volumetric and hydro-mechanical efficiency; eta_motor: swing motor volumetric.
        ls_margin, main_relief, port_relief, swing_relief, return_pressure, meter_out_loss: Pa.
        meter_out_k: outlet resistance (Pa s^2/m^6) = meter_out_loss / pump_flow^2.
        pumps: function -> tuple of 0-based pump indices; spool_flow: function -> m^3/s.
        regeneration: function -> share (0 where none); regen_cutoff, regen_loss: Pa.
        coulomb, viscous: (3,) cylinder friction (N, N s/m); stribeck_ratio; stribeck_velocity (m/s).
        swing_coulomb (N m), swing_viscous (N m s).
        cushion_length (fraction of stroke), cushion_factor.
        bsfc: g/kWh: the figure, or a map's lowest value.
        bsfc_map: None (one figure) or ``(power W (n,), speed rad/s (k,) or None, g/kWh (k, n) or (n,))``.
        sources: key -> ``"[machine.toml]"`` or ``"[rule] ..."``.
        sharing: ``"proportional"`` or ``"priority"`` (:mod:`excavator_pin.flowsharing`).
        priority: the ranks served first with ``"priority"``: tuple of tuples of function names, highest first.
    """

    model: str
    engine_speed: dict[str, float]
    torque_fraction: dict[str, float]
    pump_count: int
    pump_torque_limit: float
    pump_displacement: float
    eta_v: float
    eta_hm: float
    eta_motor: float
    ls_margin: float
    main_relief: float
    port_relief: float
    swing_relief: float
    return_pressure: float
    meter_out_loss: float
    meter_out_k: float
    pumps: dict[str, tuple[int, ...]]
    spool_flow: dict[str, float]
    regeneration: dict[str, float]
    regen_cutoff: float
    regen_loss: float
    coulomb: np.ndarray
    viscous: np.ndarray
    stribeck_ratio: float
    stribeck_velocity: float
    swing_coulomb: float
    swing_viscous: float
    cushion_length: float
    cushion_factor: float
    bsfc: float
    sources: dict[str, str]
    bsfc_map: tuple | None = None
    sharing: str = "priority"
    priority: tuple[tuple[str, ...], ...] = DEFAULT_PRIORITY

    def pump_flow_max(self, mode: str) -> float:
        """Largest flow of one pump at the mode's engine speed (m^3/s)."""
        return self.pump_displacement * self.engine_speed[_mode(mode)] / (2 * math.pi) * self.eta_v

    def hydraulic_power_limit(self, mode: str) -> float:
        """``W = eta_v eta_hm T_lim omega``: the shared torque limit as hydraulic power (W), sum of ``p_j Q_j``."""
        m = _mode(mode)
        return self.eta_v * self.eta_hm * self.pump_torque_limit * self.torque_fraction[m] * self.engine_speed[m]

    def shaft_power_limit(self, mode: str) -> float:
        """The pumps' input power at the torque limit (W)."""
        m = _mode(mode)
        return self.pump_torque_limit * self.torque_fraction[m] * self.engine_speed[m]


def _mode(mode: str) -> str:
    if mode not in MODES:
        raise ModelError(f"work mode {mode!r}: expected one of {', '.join(MODES)}")
    return mode


def hydraulics_model(model: ExcavatorModel) -> str:
    """``"circuit"`` or ``"table1"``: the ``[hydraulics] model`` of the machine file (default ``"table1"``)."""
    return circuit_spec(model).model


def _table(path, raw: dict, key: str) -> dict:
    t = raw.get(key, {})
    if not isinstance(t, dict):
        raise ModelError(f"{path}: [circuit] field {key!r}: expected an inline table, got {t!r}")
    return t


def circuit_spec(model: ExcavatorModel) -> CircuitSpec:
    """The circuit parameters of a model: its ``machine.toml`` ``[circuit]`` table, defaults for the rest.

    Read once per model (cached on the model).

    Raises:
        ModelError: a bad ``[circuit]`` value or ``[hydraulics] model``, naming the file, table and field.
    """
    cached = model._extra.get("circuit_spec")
    if cached is not None:
        return cached
    path = model._extra.get("machine_path")
    doc: dict[str, Any] = _read_toml(path) if path is not None else {}
    spec = _build(path, doc.get("hydraulics", {}), doc.get("circuit", {}), model)
    model._extra["circuit_spec"] = spec
    return spec


def _build(path, hyd: dict, raw: dict, model: ExcavatorModel) -> CircuitSpec:
    h, sw = model.hydraulics, model.swing
    where = f"{path}: [circuit]"
    kind = hyd.get("model", "table1")
    if kind not in ("circuit", "table1"):
        raise ModelError(f'{path}: [hydraulics] field \'model\': expected "circuit" or "table1", got {kind!r}')
    unknown = sorted(set(raw) - set(CIRCUIT_KEYS))
    if unknown:
        raise ModelError(f"{where}: unknown keys {unknown} (known: {', '.join(CIRCUIT_KEYS)})")
    sources: dict[str, str] = {}

    def num(key: str, default: float, rule: str, lo: float = 0.0, hi: float = math.inf, value=None) -> float:
        v = raw.get(key, None) if value is None else value
        if v is None:
            sources[key] = f"[rule] {rule}"
            return float(default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
            raise ModelError(f"{where} field {key!r}: {_expected(key, v, lo, hi)}")
        sources[key] = "[machine.toml]"
        return float(v)

    def per_mode(key: str, default: dict[str, float], lo: float, hi: float) -> dict[str, float]:
        t = _table(path, raw, key)
        bad = sorted(set(t) - set(MODES))
        if bad:
            raise ModelError(f"{where} field {key!r}: unknown modes {bad} (known: {', '.join(MODES)})")
        out = {}
        for m in MODES:
            v = t.get(m, default[m])
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
                raise ModelError(f"{where} field {key!r}.{m}: {_expected(key, v, lo, hi)}")
            out[m] = float(v)
        sources[key] = "[machine.toml]" if t else "[rule] class values"
        return out

    speeds = per_mode("engine_speed", _DEFAULT_SPEEDS, 50.0, 500.0)
    torque_fraction = per_mode("torque_fraction", _DEFAULT_TORQUE, 0.1, 1.0)
    eta_v = num("pump_volumetric_efficiency", 0.95, "0.95", 0.5, 1.0)
    eta_hm = num("pump_mechanical_efficiency", 0.90, "0.90", 0.5, 1.0)
    eta_motor = num("motor_volumetric_efficiency", 0.95, "0.95", 0.5, 1.0)
    engine = h.engine_power if h.engine_power > 0 else h.power_limit / 0.9
    torque = num(
        "pump_torque_limit", 0.95 * engine / speeds["power"], "engine power - 5 % at the power-mode speed", 1.0, 1e6
    )
    disp = num(
        "pump_displacement",
        h.pump_flow / (eta_v * speeds["power"] / (2 * math.pi)),
        "pump_flow at the power-mode speed",
        1e-7,
        1e-2,
    )
    main = h.relief_pressure
    margin = num("ls_margin", 2.0e6, "2.0 MPa", 0.0, 0.3 * main)
    port = num("port_relief", 1.1 * main, "1.1 x main relief", main, 2.0 * main)
    p_ret = num("return_pressure", 0.3e6, "0.3 MPa", 0.0, 5e6)
    mo = num("meter_out_loss", 0.7e6, "0.7 MPa at one pump's flow", 0.0, 2e7)
    n = int(h.pump_count)
    # confluence
    pt = _table(path, raw, "pumps")
    bad = sorted(set(pt) - set(FUNCTIONS))
    if bad:
        raise ModelError(f"{where} field 'pumps': unknown functions {bad} (known: {', '.join(FUNCTIONS)})")
    default_pumps = (
        {"boom_raise": (0, 1), "boom_lower": (0,), "arm_in": (0, 1), "arm_out": (0, 1)}
        | {"bucket_curl": (0, 1), "bucket_dump": (0,), "swing": (1,)}
        if n >= 2
        else dict.fromkeys(FUNCTIONS, (0,))
    )
    pumps: dict[str, tuple[int, ...]] = {}
    for f in FUNCTIONS:
        if f in pt:
            v = pt[f]
            ok = isinstance(v, list) and v and all(isinstance(k, int) and 1 <= k <= n for k in v)
            if not ok or len(set(v)) != len(v):
                raise ModelError(
                    f"{where} field 'pumps'.{f}: expected a list of distinct pump numbers 1 .. {n}, got {v!r}"
                )
            pumps[f] = tuple(sorted(k - 1 for k in v))
        else:
            pumps[f] = default_pumps[f]
    sources["pumps"] = "[machine.toml]" if pt else "[rule] 30 t class confluence"
    st = _table(path, raw, "spool_flow")
    bad = sorted(set(st) - set(FUNCTIONS))
    if bad:
        raise ModelError(f"{where} field 'spool_flow': unknown functions {bad} (known: {', '.join(FUNCTIONS)})")
    spool = {}
    for f in FUNCTIONS:
        spool[f] = num(
            f"spool_flow.{f}", len(pumps[f]) * h.pump_flow, "its pumps' rated flow", 1e-6, 1.0, value=st.get(f)
        )
    rt = _table(path, raw, "regeneration")
    bad = sorted(set(rt) - {"arm_in", "boom_lower"})
    if bad:
        raise ModelError(f"{where} field 'regeneration': unknown functions {bad} (known: arm_in, boom_lower)")
    regen = dict.fromkeys(FUNCTIONS, 0.0)
    regen["arm_in"] = num("regeneration.arm_in", 0.3, "0.3", 0.0, 1.0, value=rt.get("arm_in"))
    regen["boom_lower"] = num("regeneration.boom_lower", 0.5, "0.5", 0.0, 1.0, value=rt.get("boom_lower"))
    cut = num("regen_cutoff", 0.3 * main, "0.3 x main relief", 0.0, main)
    rloss = num("regen_loss", 0.5e6, "0.5 MPa", 0.0, 1e7)
    head = np.array([c.head_area for c in model.cylinders])

    def triple(key: str, default: np.ndarray, rule: str) -> np.ndarray:
        v = raw.get(key)
        if v is None:
            sources[key] = f"[rule] {rule}"
            return default
        arr = np.asarray(v, dtype=float) if isinstance(v, list) else None
        if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise ModelError(f"{where} field {key!r}: expected [boom, arm, bucket], 3 numbers >= 0, got {v!r}")
        sources[key] = "[machine.toml]"
        return arr

    coulomb = triple("friction_coulomb", 0.01 * head * main, "1 % of the push force at main relief")
    viscous = triple("friction_viscous", 1.3e6 * head, "1.3e6 Pa s/m x head area")
    sratio = num("stribeck_ratio", 1.2, "1.2", 1.0, 3.0)
    svel = num("stribeck_velocity", 0.01, "0.01 m/s", 1e-4, 0.2)
    sf = raw.get("swing_friction")
    t_relief = sw.relief_pressure * sw.volume_per_radian
    if sf is None:
        swc, swv = 0.08 * t_relief, 0.05 * sw.max_torque / sw.max_speed
        sources["swing_friction"] = "[rule] 8 % of the torque at swing relief; 5 % of the torque limit per max speed"
    else:
        ok = isinstance(sf, list) and len(sf) == 2 and all(isinstance(x, (int, float)) and x >= 0 for x in sf)
        if not ok:
            raise ModelError(f"{where} field 'swing_friction': expected [Coulomb N m, viscous N m s], got {sf!r}")
        swc, swv = float(sf[0]), float(sf[1])
        sources["swing_friction"] = "[machine.toml]"
    cl = num("cushion_length", 0.05, "5 % of the stroke", 0.0, 0.3)
    cf = num("cushion_factor", 20.0, "20", 0.0, 1e4)
    bsfc_map = None
    if isinstance(raw.get("bsfc"), dict):
        bsfc_map = _bsfc_map(where, raw["bsfc"])
        bsfc = float(np.min(bsfc_map[2]))
        sources["bsfc"] = "[machine.toml] map"
    else:
        bsfc = num("bsfc", 215.0, "215 g/kWh", 100.0, 500.0)
    sharing, priority = _sharing(where, raw, sources)
    return CircuitSpec(
        model=kind,
        engine_speed=speeds,
        torque_fraction=torque_fraction,
        pump_count=n,
        pump_torque_limit=torque,
        pump_displacement=disp,
        eta_v=eta_v,
        eta_hm=eta_hm,
        eta_motor=eta_motor,
        ls_margin=margin,
        main_relief=main,
        port_relief=port,
        swing_relief=sw.relief_pressure,
        return_pressure=p_ret,
        meter_out_loss=mo,
        meter_out_k=mo / h.pump_flow**2,
        pumps=pumps,
        spool_flow=spool,
        regeneration=regen,
        regen_cutoff=cut,
        regen_loss=rloss,
        coulomb=coulomb,
        viscous=viscous,
        stribeck_ratio=sratio,
        stribeck_velocity=svel,
        swing_coulomb=swc,
        swing_viscous=swv,
        cushion_length=cl,
        cushion_factor=cf,
        bsfc=bsfc,
        sources=sources,
        bsfc_map=bsfc_map,
        sharing=sharing,
        priority=priority,
    )


def _sharing(where: str, raw: dict, sources: dict) -> tuple[str, tuple[tuple[str, ...], ...]]:
    """``[circuit] sharing`` and ``priority``: the rule and its ranks (checked; defaults by the class rule)."""
    rule = raw.get("sharing")
    given = raw.get("priority")
    if rule is None:
        rule = "priority"
        sources["sharing"] = "[rule] priority (pre-compensated valves, the swing-priority valve of the 20-40 t class)"
    elif rule not in SHARING_RULES:
        raise ModelError(f'{where} field \'sharing\': expected "proportional" or "priority", got {rule!r}')
    else:
        sources["sharing"] = "[machine.toml]"
    if given is None:
        sources["priority"] = "[rule] swing" if rule == "priority" else "[rule] none"
        return rule, DEFAULT_PRIORITY
    if rule == "proportional":
        raise ModelError(
            f"{where} field 'priority': given with sharing = \"proportional\", which has no priority; "
            'set sharing = "priority" or remove priority'
        )
    expected = (
        "a list of function names, highest priority first, each entry a name or a list of names of equal rank, "
        f'e.g. ["swing", "boom_raise"] (functions: {", ".join(FUNCTIONS)})'
    )
    if not isinstance(given, list):
        raise ModelError(f"{where} field 'priority': expected {expected}, got {given!r}")
    ranks, seen = [], set()
    for k, entry in enumerate(given):
        names = entry if isinstance(entry, list) else [entry]
        if not names or not all(isinstance(x, str) for x in names):
            raise ModelError(f"{where} field 'priority' entry {k + 1}: expected {expected}, got {entry!r}")
        bad = [x for x in names if x not in FUNCTIONS]
        if bad:
            raise ModelError(
                f"{where} field 'priority' entry {k + 1}: unknown functions {bad} (known: {', '.join(FUNCTIONS)})"
            )
        twice = sorted(seen & set(names)) or sorted({x for x in names if names.count(x) > 1})
        if twice:
            raise ModelError(f"{where} field 'priority': functions {twice} listed more than once")
        seen |= set(names)
        ranks.append(tuple(names))
    sources["priority"] = "[machine.toml]"
    return rule, tuple(ranks)


def _bsfc_map(where: str, t: dict) -> tuple:
    """``[circuit] bsfc`` as a map: (power W (n,), speed rad/s (k,) or None, g/kWh (k, n) or (n,))."""
    bad = sorted(set(t) - {"power_kW", "speed_rpm", "g_kWh"})
    if bad:
        raise ModelError(f"{where} field 'bsfc': unknown keys {bad} (known: power_kW, speed_rpm, g_kWh)")

    def axis(key: str, lo: float, hi: float) -> np.ndarray:
        v = t.get(key)
        ok = (
            isinstance(v, list)
            and len(v) >= 2
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        )
        a = np.asarray(v, dtype=float) if ok else np.zeros(0)
        if not ok or not np.all(np.isfinite(a)) or np.any(a < lo) or np.any(a > hi) or np.any(np.diff(a) <= 0):
            raise ModelError(
                f"{where} field 'bsfc.{key}': expected a list of >= 2 increasing numbers in {lo:g} .. {hi:g}, got {v!r}"
            )
        return a

    power = axis("power_kW", 0.0, 5000.0) * 1e3
    speed = axis("speed_rpm", 300.0, 5000.0) * _RPM if "speed_rpm" in t else None
    g = t.get("g_kWh")
    shape = (len(power),) if speed is None else (len(speed), len(power))
    what = (
        f"{len(power)} numbers (one per power_kW)"
        if speed is None
        else (f"{len(speed)} rows (one per speed_rpm) of {len(power)} numbers (one per power_kW)")
    )
    try:
        b = np.asarray(g, dtype=float)
    except (TypeError, ValueError):
        b = np.zeros(0)
    if isinstance(g, bool) or b.shape != shape or not np.all(np.isfinite(b)) or np.any(b < 100) or np.any(b > 2000):
        raise ModelError(f"{where} field 'bsfc.g_kWh': expected {what} in 100 .. 2000 g/kWh, got {g!r}")
    return power, speed, b
