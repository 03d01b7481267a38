"""The circuit's state record: pump balance against a brute-force routing, actuator flows, the re-exports."""

from __future__ import annotations

import numpy as np

import excavator_pin as ep
from excavator_pin import circuit
from excavator_pin.circuitspec import FUNCTIONS, circuit_spec
from excavator_pin.circuitstate import CircuitState, actuator_flows, balanced_flows


def test_two_pumps_are_balanced_as_a_brute_force_routing_would(rng):
    spec = circuit_spec(ep.load_model())
    assert spec.pump_count == 2 and any(len(spec.pumps[f]) == 2 for f in FUNCTIONS)
    M = 50
    flows = {f: rng.uniform(0.0, 3e-3, M) * (rng.random(M) < 0.7) for f in FUNCTIONS}
    Q = balanced_flows(spec, flows)
    own = np.zeros((M, 2))
    shared = np.zeros(M)
    for f in FUNCTIONS:
        if len(spec.pumps[f]) == 1:
            own[:, spec.pumps[f][0]] += flows[f]
        else:
            shared += flows[f]
    np.testing.assert_allclose(Q.sum(axis=1), own.sum(axis=1) + shared, rtol=1e-14)
    for k in range(M):  # the split of the shared demand that makes the two pumps closest, on a fine grid
        s = np.linspace(0.0, shared[k], 20001)
        gap = np.abs((own[k, 0] + s) - (own[k, 1] + shared[k] - s))
        best = own[k, 0] + s[np.argmin(gap)]
        assert abs(Q[k, 0] - best) <= shared[k] / 20000 + 1e-15


def test_actuator_flows_are_the_sums_of_their_functions(rng):
    model = ep.load_model()
    tau = rng.normal(size=(6, 4)) * np.array([3e4, 3e5, 2e5, 1e5])
    v = rng.normal(size=(6, 4)) * 0.2
    st = circuit.circuit_state(model, tau, v)
    flow = dict(zip(FUNCTIONS, np.moveaxis(st.function_flow, -1, 0)))
    want = np.stack(
        [
            flow["swing"],
            flow["boom_raise"] + flow["boom_lower"],
            flow["arm_in"] + flow["arm_out"],
            flow["bucket_curl"] + flow["bucket_dump"],
        ],
        axis=-1,
    )
    np.testing.assert_array_equal(actuator_flows(st), want)
    assert isinstance(st, CircuitState)


def test_circuit_re_exports_the_state():
    assert circuit.CircuitState is CircuitState and circuit.actuator_flows is actuator_flows
