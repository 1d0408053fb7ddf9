"""The wire schema: msgpack maps with a schema version, validated on receipt.

Every message is a map with ``v`` (schema version) and ``kind``; the fields of each kind
are in ``docs/protocol.md``.  :func:`decode` turns bytes into a frozen message or raises
:class:`WireError` with a short machine-readable reason; receivers count the reasons
(:class:`RejectCounter`) and carry on.  Scalars travel as msgpack float64 and arrays as
msgpack ``bin`` of little-endian float64 (row-major), so every value survives the round trip
exactly; arrays as raw bytes decode ~30x faster than as lists of floats, and an agent reads
several plans a step.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from common.model import NU, NX

SCHEMA_VERSION = 2
MAX_PAYLOAD_BYTES = 1 << 20
MAX_PLAN_ROWS = 10_000
MAX_STEP = 10**9


class WireError(ValueError):
    """A payload that is not a valid message; ``reason`` is a short counter key."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass(frozen=True)
class Measurement:
    """An agent's localisation of itself at ``step`` (plant -> agent)."""

    agent: str
    step: int
    t_s: float
    state: np.ndarray  # (6,) SI units


@dataclass(frozen=True)
class Truth:
    """Ground truth at ``step`` and the control applied over the interval before it (plant -> logger)."""

    agent: str
    step: int
    t_s: float
    state: np.ndarray  # (6,)
    control: np.ndarray  # (2,) N, N m
    failsafe: bool


@dataclass(frozen=True)
class Control:
    """An agent's input for the interval starting at ``step`` (agent -> plant)."""

    agent: str
    step: int
    u: np.ndarray  # (2,) N, N m
    solve_s: float
    iterations: int
    success: bool


@dataclass(frozen=True)
class PlanMsg:
    """An agent's predicted states, row 0 at ``step``; ``prior`` for the pre-solve hover plan."""

    agent: str
    step: int
    states: np.ndarray  # (N+1, 6)
    prior: bool


@dataclass(frozen=True)
class Event:
    """A mission event: ``start``, ``end`` (with ``steps``), ``handover`` ..."""

    event: str
    step: int
    detail: dict[str, Any] = field(default_factory=dict)


Message = Measurement | Truth | Control | PlanMsg | Event


_F64 = np.dtype("<f8")


def _floats(values: np.ndarray) -> bytes:
    """An array on the wire: its float64 values, little-endian, row-major."""
    return np.ascontiguousarray(values, dtype=_F64).tobytes()


def encode(msg: Message) -> bytes:
    """Serialise a message (float64 exact)."""
    base: dict[str, Any] = {"v": SCHEMA_VERSION}
    if isinstance(msg, Measurement):
        base.update(kind="measurement", agent=msg.agent, step=msg.step, t_s=msg.t_s, state=_floats(msg.state))
    elif isinstance(msg, Truth):
        base.update(
            kind="truth",
            agent=msg.agent,
            step=msg.step,
            t_s=msg.t_s,
            state=_floats(msg.state),
            control=_floats(msg.control),
            failsafe=msg.failsafe,
        )
    elif isinstance(msg, Control):
        base.update(
            kind="control",
            agent=msg.agent,
            step=msg.step,
            u=_floats(msg.u),
            solve_s=float(msg.solve_s),
            iterations=int(msg.iterations),
            success=bool(msg.success),
        )
    elif isinstance(msg, PlanMsg):
        base.update(
            kind="plan",
            agent=msg.agent,
            step=msg.step,
            rows=int(msg.states.shape[0]),
            states=_floats(msg.states),
            prior=bool(msg.prior),
        )
    elif isinstance(msg, Event):
        base.update(kind="event", event=msg.event, step=msg.step, detail=msg.detail)
    else:
        raise TypeError(f"not a wire message: {type(msg).__name__}")
    return msgpack.packb(base, use_bin_type=True)


def encode_document(kind: str, body: dict[str, Any]) -> bytes:
    """A free-form document (scenario reply, metrics) wrapped with the schema version."""
    return msgpack.packb({"v": SCHEMA_VERSION, "kind": kind, "body": body}, use_bin_type=True)


def decode_document(payload: bytes, kind: str) -> dict[str, Any]:
    """Inverse of :func:`encode_document`; raises WireError."""
    raw = _unpack(payload)
    _expect_kind(raw, kind)
    body = raw.get("body")
    if not isinstance(body, dict):
        raise WireError("bad_field", "body is not a map")
    return body


def _unpack(payload: bytes) -> dict[str, Any]:
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise WireError("too_large", f"{len(payload)} bytes")
    try:
        raw = msgpack.unpackb(
            payload, raw=False, strict_map_key=True, max_bin_len=MAX_PAYLOAD_BYTES, max_ext_len=0
        )
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise WireError("undecodable", type(exc).__name__) from None
    if not isinstance(raw, dict):
        raise WireError("not_a_map", type(raw).__name__)
    if raw.get("v") != SCHEMA_VERSION:
        raise WireError("schema_version", repr(raw.get("v"))[:20])
    return raw


def _expect_kind(raw: dict[str, Any], kind: str) -> None:
    if raw.get("kind") != kind:
        raise WireError("wrong_kind", f"expected {kind}, got {str(raw.get('kind'))[:20]!r}")


def _str(raw: dict[str, Any], name: str) -> str:
    value = raw.get(name)
    if not isinstance(value, str) or not value or len(value) > 64:
        raise WireError("bad_field", name)
    return value


def _int(raw: dict[str, Any], name: str) -> int:
    value = raw.get(name)
    if isinstance(value, bool) or not isinstance(value, int) or not (-1 <= value <= MAX_STEP):
        raise WireError("bad_field", name)
    return value


def _float(raw: dict[str, Any], name: str) -> float:
    value = raw.get(name)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise WireError("bad_field", name)
    if not math.isfinite(value):
        raise WireError("not_finite", name)
    return float(value)


def _bool(raw: dict[str, Any], name: str) -> bool:
    value = raw.get(name)
    if not isinstance(value, bool):
        raise WireError("bad_field", name)
    return value


def _array(raw: dict[str, Any], name: str, size: int) -> np.ndarray:
    value = raw.get(name)
    if not isinstance(value, bytes):
        raise WireError("bad_field", name)
    if len(value) != size * _F64.itemsize:
        raise WireError("bad_size", name)
    a = np.frombuffer(value, dtype=_F64).astype(float)  # a native, writable copy
    if not np.all(np.isfinite(a)):
        raise WireError("not_finite", name)
    return a


@dataclass(frozen=True)
class Expect:
    """What a receiver knows to validate against."""

    agents: frozenset[str]
    """Known agent ids."""
    plan_rows: int = 0
    """N+1 rows a plan must have (0: any up to MAX_PLAN_ROWS)."""


def decode(payload: bytes, kind: str, expect: Expect, key_agent: str | None = None) -> Message:
    """Decode and validate one message of ``kind``.

    ``key_agent`` is the agent id in the key expression the sample arrived on; a message
    whose ``agent`` differs is a forgery and is rejected.
    """
    raw = _unpack(payload)
    _expect_kind(raw, kind)
    if kind == "event":
        detail = raw.get("detail", {})
        if not isinstance(detail, dict):
            raise WireError("bad_field", "detail")
        return Event(event=_str(raw, "event"), step=_int(raw, "step"), detail=detail)
    agent = _str(raw, "agent")
    if agent not in expect.agents:
        raise WireError("unknown_agent", agent[:32])
    if key_agent is not None and key_agent != agent:
        raise WireError("sender_mismatch", f"{agent[:32]} on key of {key_agent[:32]}")
    step = _int(raw, "step")
    if kind == "measurement":
        return Measurement(agent, step, _float(raw, "t_s"), _array(raw, "state", NX))
    if kind == "truth":
        return Truth(
            agent,
            step,
            _float(raw, "t_s"),
            _array(raw, "state", NX),
            _array(raw, "control", NU),
            _bool(raw, "failsafe"),
        )
    if kind == "control":
        return Control(
            agent,
            step,
            _array(raw, "u", NU),
            _float(raw, "solve_s"),
            _int(raw, "iterations"),
            _bool(raw, "success"),
        )
    if kind == "plan":
        rows = _int(raw, "rows")
        if not (2 <= rows <= MAX_PLAN_ROWS) or (expect.plan_rows and rows != expect.plan_rows):
            raise WireError("bad_size", "rows")
        states = _array(raw, "states", rows * NX).reshape(rows, NX)
        return PlanMsg(agent, step, states, _bool(raw, "prior"))
    raise WireError("wrong_kind", kind)


class RejectCounter:
    """Counts dropped messages per reason and logs each reason at most once a second."""

    def __init__(self, log: logging.Logger, interval_s: float = 1.0) -> None:
        self._log = log
        self._interval = interval_s
        self._counts: dict[str, int] = {}
        self._last_log: dict[str, float] = {}
        self._lock = threading.Lock()

    def reject(self, where: str, error: WireError) -> None:
        key = f"{where}:{error.reason}"
        now = time.monotonic()
        with self._lock:
            self._counts[key] = self._counts.get(key, 0) + 1
            due = now - self._last_log.get(key, -math.inf) >= self._interval
            if due:
                self._last_log[key] = now
                count = self._counts[key]
        if due:
            self._log.warning("dropped message on %s (%s), %d so far", where, error, count)

    def counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)


def order(msg: Message) -> tuple[int, int]:
    """Where a message stands in its sender's stream: (step, 0 for a prior plan else 1).

    A sender's messages of one kind only move forward, so anything at or before the last
    one admitted is a replay (or a duplicate) and is dropped.
    """
    return (msg.step, 0 if isinstance(msg, PlanMsg) and msg.prior else 1)


class StepGate:
    """Admits each (kind, agent) stream's messages only in increasing :func:`order`."""

    def __init__(self) -> None:
        self._last: dict[tuple[str, str], tuple[int, int]] = {}
        self._lock = threading.Lock()

    def admit(self, kind: str, msg: Message) -> bool:
        key = (kind, getattr(msg, "agent", ""))
        pos = order(msg)
        with self._lock:
            if key in self._last and pos <= self._last[key]:
                return False
            self._last[key] = pos
            return True


def receive(
    payload: bytes,
    kind: str,
    expect: Expect,
    rejects: RejectCounter,
    key_agent: str | None = None,
    gate: StepGate | None = None,
) -> Message | None:
    """What every subscriber does with a sample: decode and validate it and, with ``gate``,
    drop replays; a rejected payload is counted under ``kind`` and gives None."""
    try:
        msg = decode(payload, kind, expect, key_agent)
    except WireError as exc:
        rejects.reject(kind, exc)
        return None
    if gate is not None and not gate.admit(kind, msg):
        rejects.reject(kind, WireError("stale_step", str(msg.step)))
        return None
    return msg
