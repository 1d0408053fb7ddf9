"""The wire codec: exact round trips, and nothing but WireError from any bytes at all."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime import wire

AGENTS = frozenset({"leader", "f1", "f2"})
EXPECT = wire.Expect(AGENTS, plan_rows=31)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
agent = st.sampled_from(sorted(AGENTS))
step = st.integers(0, 10**6)


def vec(n: int):
    return st.lists(finite, min_size=n, max_size=n).map(np.array)


messages = st.one_of(
    st.lists(st.integers(0, 5), min_size=1, max_size=6, unique=True).flatmap(
        lambda obs: st.builds(
            wire.Measurement, agent, step, finite, st.just(tuple(obs)), vec(len(obs)), finite, finite
        )
    ),
    st.builds(wire.EstimateReport, agent, step, finite, vec(6), vec(6), vec(4)),
    st.builds(wire.Truth, agent, step, finite, vec(6), vec(2), st.booleans()),
    st.builds(wire.Control, agent, step, vec(2), finite, st.integers(0, 1000), st.booleans()),
    st.integers(0, 30).flatmap(
        lambda n: st.builds(
            wire.Control,
            agent,
            step,
            vec(2),
            finite,
            st.integers(0, 1000),
            st.booleans(),
            vec(2 * n).map(lambda a: a.reshape(-1, 2)),
        )
    ),
    st.builds(wire.PlanBroadcast, agent, step, vec(31 * 6).map(lambda a: a.reshape(31, 6)), st.booleans()),
    st.builds(
        wire.PlanBroadcast,
        agent,
        step,
        vec(31 * 6).map(lambda a: a.reshape(31, 6)),
        st.booleans(),
        st.floats(0, 10),
        st.none() | st.tuples(st.integers(0, 10**6), agent),
    ),
)


@settings(max_examples=300, deadline=None)
@given(messages)
def test_round_trip_is_exact(msg) -> None:
    back = wire.decode(wire.encode(msg), type(msg), EXPECT, msg.agent)
    for field in msg.__dataclass_fields__:
        a, b = getattr(msg, field), getattr(back, field)
        if isinstance(a, np.ndarray):
            assert a.tobytes() == b.tobytes()  # bit for bit, float64 survives msgpack
        else:
            assert a == b


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=2048), st.sampled_from([k.cls for k in wire.KINDS]))
def test_any_bytes_give_a_message_or_a_wire_error(payload: bytes, kind: type) -> None:
    try:
        wire.decode(payload, kind, EXPECT, "leader")
    except wire.WireError as exc:
        assert exc.reason


json_like = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**63 - 1) | st.floats() | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=6) | st.dictionaries(st.text(max_size=8), children, max_size=6)
    ),
    max_leaves=30,
)


@settings(max_examples=500, deadline=None)
@given(json_like, st.sampled_from([k.cls for k in wire.KINDS if k.from_agent]))
def test_any_msgpack_value_gives_a_wire_error(value, kind: type) -> None:
    payload = msgpack.packb(value)
    with pytest.raises(wire.WireError):
        wire.decode(payload, kind, EXPECT, "leader")


def _f64(*values: float) -> bytes:
    return np.array(values, dtype="<f8").tobytes()


def _control(**change) -> bytes:
    body = {
        "v": wire.SCHEMA_VERSION,
        "kind": "control",
        "agent": "f1",
        "step": 3,
        "u": _f64(0.27, 0.0),
        "solve_s": 0.001,
    }
    body.update(iterations=2, success=True)
    body.update(change)
    return msgpack.packb(body)


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"v": 1}, "schema_version"),
        ({"kind": "plan"}, "wrong_kind"),
        ({"agent": "ghost"}, "unknown_agent"),
        ({"agent": "f2"}, "sender_mismatch"),
        ({"u": _f64(math.nan, 0.0)}, "not_finite"),
        ({"u": _f64(math.inf, 0.0)}, "not_finite"),
        ({"u": _f64(0.27)}, "bad_size"),
        ({"u": _f64(0.27) * 100_000}, "bad_size"),
        ({"u": _f64(0.27, 0.0)[:-1]}, "bad_size"),
        ({"u": [0.27, 0.0]}, "bad_field"),
        ({"u": "0.27"}, "bad_field"),
        ({"step": True}, "bad_field"),
        ({"step": -5}, "bad_field"),
        ({"solve_s": "fast"}, "bad_field"),
    ],
)
def test_each_defect_has_its_reason(change: dict, reason: str) -> None:
    with pytest.raises(wire.WireError) as info:
        wire.decode(_control(**change), wire.Control, EXPECT, "f1")
    assert info.value.reason == reason


def test_oversized_payload_is_rejected_before_decoding() -> None:
    with pytest.raises(wire.WireError) as info:
        wire.decode(b"\x00" * (wire.MAX_PAYLOAD_BYTES + 1), wire.Control, EXPECT)
    assert info.value.reason == "too_large"


def test_plan_rows_must_match_the_horizon() -> None:
    plan = wire.PlanBroadcast("f1", 1, np.zeros((5, 6)), False)
    with pytest.raises(wire.WireError) as info:
        wire.decode(wire.encode(plan), wire.PlanBroadcast, EXPECT, "f1")
    assert info.value.reason == "bad_size"


def _plan(agent: str, step: int, prior: bool = False) -> wire.PlanBroadcast:
    return wire.PlanBroadcast(agent, step, np.zeros((31, 6)), prior)


def test_step_window_admits_each_position_once_and_keeps_prior_then_solved() -> None:
    gate = wire.StepWindow(lambda: -1, behind=8, ahead=2)
    assert gate.admit(_plan("f1", 0, prior=True)) is None
    assert gate.admit(_plan("f1", 0)) is None
    assert gate.admit(_plan("f1", 0)) == "duplicate"
    assert gate.admit(_plan("f1", 1)) is None
    assert gate.admit(_plan("f1", 0, prior=True)) == "duplicate"
    assert gate.admit(_plan("f2", 0)) is None  # streams are per agent
    assert gate.admit(wire.Control("f1", 0, np.zeros(2), 0.0, 1, True)) is None  # and per kind


def test_step_window_refuses_what_is_far_from_the_clock_and_a_future_step_shuts_nothing_out() -> None:
    clock = [100]
    gate = wire.StepWindow(lambda: clock[0], behind=8, ahead=2)
    assert gate.admit(_plan("f2", 91)) == "out_of_window"
    assert gate.admit(_plan("f2", 103)) == "out_of_window"
    assert gate.admit(_plan("f2", 102)) is None  # a forged plan two steps ahead...
    assert gate.admit(_plan("f2", 99)) is None  # ...leaves the genuine one of step k-1 its place
    assert gate.admit(_plan("f2", 92)) is None  # late but in the window


def test_step_window_stays_bounded_under_a_flood_of_every_position() -> None:
    clock = [0]
    gate = wire.StepWindow(lambda: clock[0], behind=8, ahead=2)
    for k in range(1000):
        clock[0] = k
        for step in range(k - 20, k + 20):
            for prior in (False, True):
                gate.admit(_plan("f2", max(step, 0), prior))
    assert max(len(seen) for seen in gate._seen.values()) <= 2 * (8 + 2 + 1)
    assert max(len(oldest) for oldest in gate._oldest.values()) <= 2 * (8 + 2 + 1)
    assert gate.admit(_plan("f2", 999)) == "duplicate"  # what is in the window is remembered
    assert gate.admit(_plan("f2", 990)) == "out_of_window"


def test_reject_counter_counts_every_drop() -> None:
    import logging

    counter = wire.RejectCounter(logging.getLogger("test"))
    for _ in range(5):
        counter.reject("plan", wire.WireError("bad_size"))
    counter.reject("control", wire.WireError("not_finite"))
    assert counter.counts() == {"plan:bad_size": 5, "control:not_finite": 1}


def test_a_new_kind_is_one_registry_entry(tmp_path) -> None:
    """Declaring a kind (a Message dataclass and its entry) is all it takes: it encodes,
    decodes, validates and gets a flight-log channel and schema, with no other code touched."""
    from dataclasses import dataclass

    from recorder.flight_log import FlightLog, read_log, schemas

    @dataclass(frozen=True)
    class Battery(wire.Message):
        agent: str
        step: int
        volts: np.ndarray
        charging: bool

    kind = wire.Kind(
        "battery",
        Battery,
        (
            wire.AGENT,
            wire.STEP,
            wire.Field("volts", wire.Vector(("cell1", "cell2"), ("V", "V")), "cell voltages"),
            wire.Field("charging", wire.Flag(), "on the charger"),
        ),
        "a throw-away kind",
    )
    registry = wire.Registry([*wire.KINDS, kind])
    with pytest.raises(TypeError, match="not a wire Message"):
        wire.Kind("plain", dict, (), "a class that is no Message")
    msg = Battery("f1", 7, np.array([3.7, 3.6]), False)
    back = registry.decode(registry.encode(msg), Battery, EXPECT, "f1")
    assert back.step == 7 and back.volts.tobytes() == msg.volts.tobytes() and back.charging is False
    bad = msgpack.packb(
        {"v": wire.SCHEMA_VERSION, "kind": "battery", "agent": "f1", "step": 7, "volts": _f64(math.nan, 1.0)}
    )
    with pytest.raises(wire.WireError, match="not_finite"):
        registry.decode(bad, Battery, EXPECT, "f1")
    with pytest.raises(wire.WireError, match="sender_mismatch"):
        registry.decode(registry.encode(msg), Battery, EXPECT, "f2")
    schema = schemas(registry)["battery"]
    assert schema["properties"]["volts"]["properties"]["cell1"]["description"] == "cell1 (V)"
    log = FlightLog(tmp_path / "f.mcap", ("leader", "f1"), {}, registry)
    log.write_message(msg, 0.05)
    log.close()
    topics = [t for t, _, _ in read_log(tmp_path / "f.mcap").messages]
    assert topics == ["/battery/f1"]


def test_a_dataclass_and_its_declared_fields_must_agree() -> None:
    with pytest.raises(TypeError, match="fields"):
        wire.Kind("bad", wire.Control, (wire.AGENT, wire.STEP), "fields missing")


@pytest.mark.parametrize(
    ("observed", "values", "reason"),
    [
        ([0, 2], _f64(1.0), "bad_size"),  # two states, one reading
        ([0, 0], _f64(1.0, 2.0), "bad_field"),  # a state twice
        ([0, 6], _f64(1.0, 2.0), "bad_field"),  # no state 6
        ([], b"", "bad_field"),
        ([0, 2, 4, 5], _f64(1, 2, 3, 4), "sensor_mismatch"),  # not what this agent's sensors read
    ],
)
def test_a_measurement_must_read_the_agents_own_sensors(observed: list, values: bytes, reason: str) -> None:
    expect = wire.Expect(AGENTS, observed=(0, 2, 4))
    body = {"v": wire.SCHEMA_VERSION, "kind": "measurement", "agent": "f1", "step": 3, "t_s": 0.15}
    body |= {"observed": observed, "deadline_s": 2.0, "held_s": -1.0}
    with pytest.raises(wire.WireError) as info:
        wire.decode(msgpack.packb({**body, "values": values}), wire.Measurement, expect, "f1")
    assert info.value.reason == reason


def test_a_message_of_another_flight_is_rejected_as_wrong_run() -> None:
    msg = wire.Control("f1", 3, np.array([0.27, 0.0]), 0.001, 2, True)
    mine = wire.Expect(AGENTS, run="a1b2c3d4e5f60718")
    assert wire.decode(wire.encode(msg, run="a1b2c3d4e5f60718"), wire.Control, mine, "f1").step == 3
    for payload in (wire.encode(msg, run="ffffffffffffffff"), wire.encode(msg)):
        with pytest.raises(wire.WireError) as info:
            wire.decode(payload, wire.Control, mine, "f1")
        assert info.value.reason == "wrong_run"


@pytest.mark.parametrize(
    "follows", [[1], [1, "f1", 2], ["1", "f1"], [True, "f1"], [-1, "f1"], [1, ""], [1, "x" * 65], 7, "f1"]
)
def test_a_plan_following_a_malformed_claim_is_a_bad_field(follows) -> None:
    raw = msgpack.unpackb(wire.encode(_plan("f1", 3)))
    raw["follows"] = follows
    with pytest.raises(wire.WireError) as err:
        wire.decode(msgpack.packb(raw), wire.PlanBroadcast, EXPECT, "f1")
    assert err.value.reason == "bad_field" and str(err.value) == "bad_field: follows"


def test_a_document_carries_its_flight_as_every_message_does() -> None:
    import msgpack

    payload = wire.encode_document("metrics", {"tracking_rmse_m": 0.05}, run="0123456789abcdef")
    raw = msgpack.unpackb(payload)
    assert raw["v"] == wire.SCHEMA_VERSION and raw["kind"] == "metrics" and raw["run"] == "0123456789abcdef"
    assert wire.decode_document(payload, "metrics") == {"tracking_rmse_m": 0.05}
    with pytest.raises(wire.WireError, match="wrong_kind"):
        wire.decode_document(payload, "scenario")
