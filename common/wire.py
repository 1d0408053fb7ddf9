"""The wire schema: msgpack maps with a schema version, validated on receipt.

Every message is a map with ``v`` (schema version) and ``kind``.  Each kind is declared
once, as a :class:`Kind` in a :class:`Registry`: its frozen dataclass and the codec of each
field.  Encoding, decoding with validation, the flight log's JSON record and its JSON
Schema are all derived from that one declaration, so adding a kind is adding an entry
(docs/protocol.md lists the fields).

:func:`decode` turns bytes into a frozen message or raises :class:`WireError` with a short
machine-readable reason; receivers count the reasons (:class:`RejectCounter`) and carry on.
Scalars travel as msgpack float64 and arrays as msgpack ``bin`` of little-endian float64
(row-major), so every value survives the round trip exactly; arrays as raw bytes decode
~30x faster than as lists of floats, and an agent reads several plans a step.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from common.model import INPUT_NAMES, INPUT_UNITS, NU, NX, STATE_NAMES, STATE_UNITS

SCHEMA_VERSION = 3
MAX_PAYLOAD_BYTES = 1 << 20
MAX_PLAN_ROWS = 10_000
MAX_STEP = 10**9
MAX_TEXT = 64


class WireError(ValueError):
    """A payload that is not a valid message; ``reason`` is a short counter key."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass(frozen=True)
class Expect:
    """What a receiver knows to validate against."""

    agents: frozenset[str]
    """Known agent ids."""
    plan_rows: int = 0
    """N+1 rows a plan must have (0: any up to MAX_PLAN_ROWS)."""
    observed: tuple[int, ...] = ()
    """The states a measurement must read, in order (empty: any)."""
    run: str = ""
    """The flight's nonce every message must carry (empty: not checked)."""


# -- field codecs: one per kind of value on the wire -------------------------------------
_F64 = np.dtype("<f8")


def _floats(values: np.ndarray) -> bytes:
    """An array on the wire: its float64 values, little-endian, row-major."""
    return np.ascontiguousarray(values, dtype=_F64).tobytes()


def _array_from(value: Any, name: str, size: int) -> np.ndarray:
    if not isinstance(value, bytes):
        raise WireError("bad_field", name)
    if len(value) != size * _F64.itemsize:
        raise WireError("bad_size", name)
    a = np.frombuffer(value, dtype=_F64).astype(float)  # a native, writable copy
    if not np.all(np.isfinite(a)):
        raise WireError("not_finite", name)
    return a


class _Scalar:
    """A value msgpack carries as is: checked, encoded, logged and described the same way."""

    json_type = ""
    cast: Callable[[Any], Any] = staticmethod(lambda value: value)
    """Plain Python value for msgpack (numpy scalars are not)."""
    default: Any = None
    """The value of a missing field (None: a missing field is a bad one)."""

    def valid(self, value: Any) -> bool:
        raise NotImplementedError

    def encode(self, name: str, value: Any) -> dict[str, Any]:
        return {name: self.cast(value)}

    def decode(self, raw: dict[str, Any], name: str) -> Any:
        value = raw.get(name, self.default)
        if not self.valid(value):
            raise WireError("bad_field", name)
        return value

    def record(self, value: Any) -> Any:
        return value

    def schema(self, description: str) -> dict[str, Any]:
        return {"type": self.json_type, "description": description}


@dataclass(frozen=True)
class Text(_Scalar):
    """A non-empty string of at most 64 characters (ids, event names)."""

    json_type = "string"

    def valid(self, value: Any) -> bool:
        return isinstance(value, str) and 0 < len(value) <= MAX_TEXT


@dataclass(frozen=True)
class Integer(_Scalar):
    """An integer in [lo, hi] (steps, counts)."""

    lo: int = -1
    hi: int = MAX_STEP
    json_type = "integer"
    cast = int

    def valid(self, value: Any) -> bool:
        return isinstance(value, int) and not isinstance(value, bool) and self.lo <= value <= self.hi


@dataclass(frozen=True)
class Number(_Scalar):
    """A finite float64."""

    json_type = "number"
    cast = float

    def valid(self, value: Any) -> bool:
        return isinstance(value, int | float) and not isinstance(value, bool)

    def decode(self, raw: dict[str, Any], name: str) -> float:
        value = super().decode(raw, name)
        if not math.isfinite(value):
            raise WireError("not_finite", name)
        return float(value)


@dataclass(frozen=True)
class Sigma(Number):
    """A finite float64 >= 0 (a standard deviation); a missing one is 0."""

    default = 0.0

    def valid(self, value: Any) -> bool:
        return super().valid(value) and value >= 0


@dataclass(frozen=True)
class Flag(_Scalar):
    """A boolean."""

    json_type = "boolean"
    cast = bool

    def valid(self, value: Any) -> bool:
        return isinstance(value, bool)


@dataclass(frozen=True)
class Mapping(_Scalar):
    """A free-form msgpack map (an event's details); missing is empty."""

    json_type = "object"
    default = {}  # noqa: RUF012 - read only: decode hands out copies

    def valid(self, value: Any) -> bool:
        return isinstance(value, dict)

    def decode(self, raw: dict[str, Any], name: str) -> dict[str, Any]:
        return dict(super().decode(raw, name))  # each message its own map, never the shared default


def _named_schema(
    names: tuple[str, ...], units: tuple[str, ...], item: dict[str, Any], description: str
) -> dict[str, Any]:
    props = {n: {**item, "description": f"{n} ({u})"} for n, u in zip(names, units, strict=True)}
    return {"type": "object", "description": description, "properties": props}


@dataclass(frozen=True)
class Vector:
    """A fixed-length float64 array with a name and unit per entry; the flight log writes it
    as named fields (``state.y``)."""

    names: tuple[str, ...]
    units: tuple[str, ...]

    def encode(self, name: str, value: np.ndarray) -> dict[str, Any]:
        return {name: _floats(value)}

    def decode(self, raw: dict[str, Any], name: str) -> np.ndarray:
        return _array_from(raw.get(name), name, len(self.names))

    def record(self, value: np.ndarray) -> Any:
        return {n: float(v) for n, v in zip(self.names, value, strict=True)}

    def schema(self, description: str) -> dict[str, Any]:
        return _named_schema(self.names, self.units, {"type": "number"}, description)


@dataclass(frozen=True)
class Rows:
    """A (rows, len(names)) float64 array; its row count travels as ``rows_key``.  The flight
    log writes one list per column (``states.y[]``)."""

    names: tuple[str, ...]
    units: tuple[str, ...]
    rows_key: str = "rows"

    def encode(self, name: str, value: np.ndarray) -> dict[str, Any]:
        return {self.rows_key: int(value.shape[0]), name: _floats(value)}

    def decode(self, raw: dict[str, Any], name: str) -> np.ndarray:
        rows = Integer(2, MAX_PLAN_ROWS).decode(raw, self.rows_key)
        cols = len(self.names)
        return _array_from(raw.get(name), name, rows * cols).reshape(rows, cols)

    def record(self, value: np.ndarray) -> Any:
        return dict(zip(self.names, np.ascontiguousarray(value.T, dtype=np.float64), strict=True))

    def schema(self, description: str) -> dict[str, Any]:
        column = {"type": "array", "items": {"type": "number"}}
        return _named_schema(self.names, self.units, column, description)


@dataclass(frozen=True)
class LaterRows(Rows):
    """Rows that may be none (zero rows); missing is none."""

    def decode(self, raw: dict[str, Any], name: str) -> np.ndarray:
        if name not in raw and self.rows_key not in raw:
            return np.zeros((0, len(self.names)))
        rows = Integer(0, MAX_PLAN_ROWS).decode(raw, self.rows_key)
        cols = len(self.names)
        return _array_from(raw.get(name), name, rows * cols).reshape(rows, cols)


@dataclass(frozen=True)
class StateIndices:
    """Distinct state indices (1 to 6 of them) in a chosen order; the flight log writes
    their names (``["y", "z", "phi", "dphi"]``)."""

    def encode(self, name: str, value: tuple[int, ...]) -> dict[str, Any]:
        return {name: [int(i) for i in value]}

    def decode(self, raw: dict[str, Any], name: str) -> tuple[int, ...]:
        value = raw.get(name)
        if not isinstance(value, list) or not 1 <= len(value) <= NX:
            raise WireError("bad_field", name)
        if any(isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < NX for i in value):
            raise WireError("bad_field", name)
        if len(set(value)) != len(value):
            raise WireError("bad_field", name)
        return tuple(value)

    def record(self, value: tuple[int, ...]) -> Any:
        return [STATE_NAMES[i] for i in value]

    def schema(self, description: str) -> dict[str, Any]:
        return {
            "type": "array",
            "items": {"type": "string", "enum": list(STATE_NAMES)},
            "description": description,
        }


@dataclass(frozen=True)
class Readings:
    """1 to 6 float64 values whose meaning another field gives (a measurement's rows)."""

    def encode(self, name: str, value: np.ndarray) -> dict[str, Any]:
        return {name: _floats(value)}

    def decode(self, raw: dict[str, Any], name: str) -> np.ndarray:
        value = raw.get(name)
        if not isinstance(value, bytes) or not 1 <= len(value) // _F64.itemsize <= NX:
            raise WireError("bad_size" if isinstance(value, bytes) else "bad_field", name)
        return _array_from(value, name, len(value) // _F64.itemsize)

    def record(self, value: np.ndarray) -> Any:
        return [float(v) for v in value]

    def schema(self, description: str) -> dict[str, Any]:
        return {"type": "array", "items": {"type": "number"}, "description": description}


@dataclass(frozen=True)
class RelativeReadings:
    """A map from another agent's id to a (range m, bearing rad) reading of it, each as 16
    bytes of float64; missing is empty, at most 256 entries, ranges >= 0."""

    MAX_ENTRIES = 256

    def encode(self, name: str, value: dict[str, np.ndarray]) -> dict[str, Any]:
        return {name: {k: _floats(v) for k, v in value.items()}}

    def decode(self, raw: dict[str, Any], name: str) -> dict[str, np.ndarray]:
        value = raw.get(name, {})
        if not isinstance(value, dict) or len(value) > self.MAX_ENTRIES:
            raise WireError("bad_field", name)
        out = {}
        for key, reading in value.items():
            if not isinstance(key, str) or not 0 < len(key) <= MAX_TEXT:
                raise WireError("bad_field", name)
            out[key] = _array_from(reading, name, 2)
            if out[key][0] < 0:
                raise WireError("bad_field", name)
        return out

    def record(self, value: dict[str, np.ndarray]) -> Any:
        return {k: {"range_m": float(v[0]), "bearing_rad": float(v[1])} for k, v in value.items()}

    def schema(self, description: str) -> dict[str, Any]:
        reading = _named_schema(("range_m", "bearing_rad"), ("m", "rad"), {"type": "number"}, "one reading")
        return {"type": "object", "additionalProperties": reading, "description": description}


@dataclass(frozen=True)
class Names:
    """Up to 256 distinct agent ids (strings of 1-64 characters); missing is none."""

    def encode(self, name: str, value: tuple[str, ...]) -> dict[str, Any]:
        return {name: list(value)}

    def decode(self, raw: dict[str, Any], name: str) -> tuple[str, ...]:
        value = raw.get(name, [])
        if not isinstance(value, list) or len(value) > RelativeReadings.MAX_ENTRIES:
            raise WireError("bad_field", name)
        if any(not isinstance(v, str) or not 0 < len(v) <= MAX_TEXT for v in value) or len(set(value)) != len(
            value
        ):
            raise WireError("bad_field", name)
        return tuple(value)

    def record(self, value: tuple[str, ...]) -> Any:
        return list(value)

    def schema(self, description: str) -> dict[str, Any]:
        return {"type": "array", "items": {"type": "string"}, "description": description}


@dataclass(frozen=True)
class ClaimRef:
    """A claim to lead, ``[term, agent]`` (an int in [0, MAX_STEP], an id of 1-64
    characters); missing is none."""

    def encode(self, name: str, value: tuple[int, str] | None) -> dict[str, Any]:
        return {} if value is None else {name: [int(value[0]), value[1]]}

    def decode(self, raw: dict[str, Any], name: str) -> tuple[int, str] | None:
        value = raw.get(name)
        if value is None:
            return None
        if not (isinstance(value, list) and len(value) == 2):
            raise WireError("bad_field", name)
        term, agent = value
        if not (isinstance(term, int) and not isinstance(term, bool) and 0 <= term <= MAX_STEP):
            raise WireError("bad_field", name)
        if not (isinstance(agent, str) and 0 < len(agent) <= MAX_TEXT):
            raise WireError("bad_field", name)
        return (term, agent)

    def record(self, value: tuple[int, str] | None) -> Any:
        return None if value is None else list(value)

    def schema(self, description: str) -> dict[str, Any]:
        items = [{"type": "integer", "minimum": 0}, {"type": "string"}]
        return {"type": ["array", "null"], "prefixItems": items, "description": description}


@dataclass(frozen=True)
class Tally:
    """Message kind -> a count (int >= 0), for up to 16 kinds; missing is none."""

    MAX_ENTRIES = 16

    def encode(self, name: str, value: dict[str, int]) -> dict[str, Any]:
        return {name: {str(k): int(v) for k, v in value.items()}}

    def decode(self, raw: dict[str, Any], name: str) -> dict[str, int]:
        value = raw.get(name, {})
        if not isinstance(value, dict) or len(value) > self.MAX_ENTRIES:
            raise WireError("bad_field", name)
        for k, v in value.items():
            if not isinstance(k, str) or not 0 < len(k) <= MAX_TEXT:
                raise WireError("bad_field", name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**53:
                raise WireError("bad_field", name)
        return dict(value)

    def record(self, value: dict[str, int]) -> Any:
        return dict(value)

    def schema(self, description: str) -> dict[str, Any]:
        return {"type": "object", "additionalProperties": {"type": "integer"}, "description": description}


Codec = (
    Text
    | Integer
    | Number
    | Flag
    | Vector
    | Rows
    | Mapping
    | Tally
    | StateIndices
    | Readings
    | RelativeReadings
    | Names
    | ClaimRef
)


@dataclass(frozen=True)
class Field:
    """One field of a message kind: its name (as in the dataclass), codec and meaning."""

    name: str
    codec: Codec
    description: str


AGENT = Field("agent", Text(), "sender's agent id (must equal the id in the key)")
STEP = Field("step", Integer(), "control interval index k")
TIME = Field("t_s", Number(), "simulated time (s)")


@dataclass(frozen=True)
class Kind:
    """A message kind: the dataclass it decodes to and the codec of every field.

    ``from_agent``: the first field is ``agent``, a known id equal to the key's last
    segment.  ``check`` validates the decoded message against what the receiver expects.
    """

    name: str
    cls: type
    fields: tuple[Field, ...]
    description: str
    from_agent: bool = True
    check: Callable[[Any, Expect], None] | None = None

    def __post_init__(self) -> None:
        declared = [f.name for f in dataclasses.fields(self.cls)]
        if declared != [f.name for f in self.fields]:
            raise TypeError(f"kind {self.name}: fields {[f.name for f in self.fields]} != {declared}")

    def json_schema(self) -> dict[str, Any]:
        """The JSON Schema of this kind's flight-log record."""
        props = {f.name: f.codec.schema(f.description) for f in self.fields}
        props.setdefault("t_s", TIME.codec.schema(TIME.description))
        return {
            "type": "object",
            "description": f"formation {self.name}: {self.description}",
            "properties": props,
        }


# -- the messages ------------------------------------------------------------------------
@dataclass(frozen=True)
class AgentStep:
    """What every agent-sent or per-agent message starts with: whose, and which step."""

    agent: str
    step: int


@dataclass(frozen=True)
class AgentSample(AgentStep):
    """A per-agent message about the instant t_s = step dt."""

    t_s: float


@dataclass(frozen=True)
class Measurement(AgentSample):
    """What an agent's sensors read at ``step`` (plant -> agent): ``values[i]`` is a reading
    of state ``observed[i]`` (common.sensors)."""

    observed: tuple[int, ...]
    values: np.ndarray  # (len(observed),) in the states' units
    deadline_s: float
    """How long, from publishing this, the plant waits for this step's control (s, its clock)."""
    held_s: float
    """How long before publishing this the plant had this agent's previous control (s, its
    clock); negative when it had none.  With the agent's own times it measures the link's
    round trip (agents.step_budget)."""
    relative: dict[str, np.ndarray] = field(default_factory=dict)
    """The relative sensor's (range m, bearing rad) to each other agent in range."""


@dataclass(frozen=True)
class EstimateReport(AgentSample):
    """An agent's state estimate at ``step`` (agent -> logger)."""

    state: np.ndarray  # (6,)
    covariance_diag: np.ndarray  # (6,) unit^2
    innovation: np.ndarray  # (len(observed),): reading minus its prediction
    suspects: tuple[str, ...] = ()
    """The other agents this one has found suspect so far (agents/separation.py)."""
    sent: dict[str, int] = field(default_factory=dict)
    """Kind -> how many messages of it this agent has sent in the flight so far, this one
    included: what the logger checks its record against."""


@dataclass(frozen=True)
class Truth(AgentSample):
    """Ground truth at ``step`` and the control applied over the interval before it (plant -> logger)."""

    state: np.ndarray  # (6,)
    control: np.ndarray  # (2,) N, N m
    failsafe: bool


@dataclass(frozen=True)
class Control(AgentStep):
    """An agent's input for the interval starting at ``step`` (agent -> plant), and its
    plan's inputs for the intervals after it: what the plant flies on a tick whose control
    is missing, until they are used up (then hover)."""

    u: np.ndarray  # (2,) N, N m
    solve_s: float
    iterations: int
    success: bool
    ahead: np.ndarray = field(default_factory=lambda: np.zeros((0, NU)))
    """(rows, 2) N, N m: the plan's inputs from step + 1 on."""


@dataclass(frozen=True)
class PlanBroadcast(AgentStep):
    """An agent's predicted states as broadcast to its neighbours, row 0 at ``step``;
    ``prior`` for the pre-solve hover plan.  (The numerics' own value is ``common.plan.Plan``.)"""

    states: np.ndarray  # (N+1, 6)
    prior: bool
    position_sigma_m: float = 0.0
    """The sender's position uncertainty (one standard deviation, m) at row 0."""
    follows: tuple[int, str] | None = None
    """The claim to lead (term, agent) the sender follows or holds: the leadership said in
    band too (agents/leadership.py ``heard``), for a view whose tokens never came."""


@dataclass(frozen=True)
class Event:
    """A mission event: ``start``, ``end`` (with ``steps``), ``handover`` ..."""

    event: str
    step: int
    detail: dict[str, Any] = field(default_factory=dict)


def _readings_match(msg: Measurement, expect: Expect) -> None:
    if len(msg.values) != len(msg.observed):
        raise WireError("bad_size", "values")
    if any(a not in expect.agents or a == msg.agent for a in msg.relative):
        raise WireError("unknown_agent", "relative")
    if expect.observed and msg.observed != expect.observed:
        raise WireError("sensor_mismatch", f"{list(msg.observed)}")


def _plan_rows(msg: PlanBroadcast, expect: Expect) -> None:
    if expect.plan_rows and msg.states.shape[0] != expect.plan_rows:
        raise WireError("bad_size", "rows")


_STATE = Vector(STATE_NAMES, STATE_UNITS)
_SQUARED = tuple(f"({u})^2" for u in STATE_UNITS)
_INPUT = Vector(INPUT_NAMES, INPUT_UNITS)


class Registry:
    """The message kinds a process speaks, by name and by class."""

    def __init__(self, kinds: Iterable[Kind]) -> None:
        self._by_name: dict[str, Kind] = {}
        self._by_cls: dict[type, Kind] = {}
        for kind in kinds:
            if kind.name in self._by_name or kind.cls in self._by_cls:
                raise ValueError(f"kind {kind.name!r} declared twice")
            self._by_name[kind.name] = kind
            self._by_cls[kind.cls] = kind

    def __iter__(self) -> Iterator[Kind]:
        return iter(self._by_name.values())

    def of(self, msg_or_cls: Any) -> Kind:
        """The kind of a message instance or class."""
        cls = msg_or_cls if isinstance(msg_or_cls, type) else type(msg_or_cls)
        try:
            return self._by_cls[cls]
        except KeyError:
            raise TypeError(f"not a wire message: {cls.__name__}") from None

    def named(self, name: str) -> Kind:
        try:
            return self._by_name[name]
        except KeyError:
            raise WireError("wrong_kind", name[:20]) from None

    def encode(self, msg: Any, run: str = "") -> bytes:
        """Serialise a message (float64 exact), bound to flight ``run`` when given."""
        kind = self.of(msg)
        body: dict[str, Any] = {"v": SCHEMA_VERSION, "kind": kind.name}
        if run:
            body["run"] = run
        for f in kind.fields:
            body.update(f.codec.encode(f.name, getattr(msg, f.name)))
        return msgpack.packb(body, use_bin_type=True)

    def decode(self, payload: bytes, cls: type, expect: Expect, key_agent: str | None = None) -> Any:
        """Decode and validate one message of class ``cls``.

        ``key_agent`` is the agent id in the key expression the sample arrived on; a message
        whose ``agent`` differs is a forgery and is rejected.
        """
        raw = _unpack(payload)
        return self.decode_fields(raw, self.check_header(raw, cls, expect), expect, key_agent)

    def check_header(self, raw: dict[str, Any], cls: type, expect: Expect) -> Kind:
        """The kind of ``cls``, if ``raw`` is of that kind and of this flight (raises WireError)."""
        kind = self.of(cls)
        _expect_kind(raw, kind.name)
        if expect.run and raw.get("run") != expect.run:
            raise WireError("wrong_run", str(raw.get("run"))[:20])
        return kind

    def decode_fields(self, raw: dict[str, Any], kind: Kind, expect: Expect, key_agent: str | None) -> Any:
        """The message of ``kind`` in ``raw``, whose header :meth:`check_header` has passed."""
        values: dict[str, Any] = {}
        for f in kind.fields:
            values[f.name] = f.codec.decode(raw, f.name)
            if kind.from_agent and f is kind.fields[0]:
                _check_sender(values[f.name], expect, key_agent)
        msg = kind.cls(**values)
        if kind.check is not None:
            kind.check(msg, expect)
        return msg

    def record(self, msg: Any, dt_s: float) -> tuple[str, str | None, float, dict[str, Any]]:
        """(kind name, agent or None, simulated time s, JSON body) of a message for the flight
        log; a kind without ``t_s`` is stamped at ``step * dt_s``."""
        kind = self.of(msg)
        body = {f.name: f.codec.record(getattr(msg, f.name)) for f in kind.fields}
        t_s = float(body.get("t_s", msg.step * dt_s))
        body["t_s"] = t_s
        return kind.name, (msg.agent if kind.from_agent else None), t_s, body


def _check_sender(agent: str, expect: Expect, key_agent: str | None) -> None:
    if agent not in expect.agents:
        raise WireError("unknown_agent", agent[:32])
    if key_agent is not None and key_agent != agent:
        raise WireError("sender_mismatch", f"{agent[:32]} on key of {key_agent[:32]}")


KINDS = Registry(
    [
        Kind(
            "measurement",
            Measurement,
            (
                AGENT,
                STEP,
                TIME,
                Field("observed", StateIndices(), "the states read, in the order of values"),
                Field("values", Readings(), "the readings at t_s, in the observed states' units"),
                Field("deadline_s", Number(), "how long the plant waits for this step's control (s)"),
                Field(
                    "held_s",
                    Number(),
                    "since the plant had the previous control (s; < 0: none)",
                ),
                Field(
                    "relative",
                    RelativeReadings(),
                    "other agent id -> (range m, bearing rad) of the relative sensor (missing: none)",
                ),
            ),
            "what an agent's sensors read (plant -> agent)",
            check=_readings_match,
        ),
        Kind(
            "estimate",
            EstimateReport,
            (
                AGENT,
                STEP,
                TIME,
                Field("state", _STATE, "the agent's estimate of its state at t_s"),
                Field("covariance_diag", Vector(STATE_NAMES, _SQUARED), "diagonal of its covariance"),
                Field("innovation", Readings(), "reading minus its prediction, per observed state"),
                Field("suspects", Names(), "the agents it has found suspect so far (missing: none)"),
                Field(
                    "sent",
                    Tally(),
                    "kind -> messages of it the agent has sent so far, this one included (missing: none)",
                ),
            ),
            "an agent's state estimate (agent -> logger)",
        ),
        Kind(
            "truth",
            Truth,
            (
                AGENT,
                STEP,
                TIME,
                Field("state", _STATE, "ground truth at t_s"),
                Field("control", _INPUT, "input applied over the interval before t_s (saturated)"),
                Field(
                    "failsafe",
                    Flag(),
                    "no control arrived: the agent's last plan's input was applied, or hover once used up",
                ),
            ),
            "ground truth (plant -> logger)",
        ),
        Kind(
            "control",
            Control,
            (
                AGENT,
                STEP,
                Field("u", _INPUT, "input for the interval from t_s"),
                Field("solve_s", Number(), "solver wall time (s)"),
                Field("iterations", Integer(), "solver iterations"),
                Field("success", Flag(), "false: the safe fallback"),
                Field(
                    "ahead",
                    LaterRows(INPUT_NAMES, INPUT_UNITS, "ahead_rows"),
                    "the plan's inputs for the intervals after this one, row 0 from t_s + dt (missing: none)",
                ),
            ),
            "an agent's input (agent -> plant)",
        ),
        Kind(
            "plan",
            PlanBroadcast,
            (
                AGENT,
                STEP,
                Field("states", Rows(STATE_NAMES, STATE_UNITS), "predicted states, row 0 at t_s"),
                Field("prior", Flag(), "hover plan announced before the first solve"),
                Field(
                    "position_sigma_m",
                    Sigma(),
                    "the sender's position standard deviation at row 0 (m; missing: 0)",
                ),
                Field("follows", ClaimRef(), "the claim [term, agent] the sender follows (missing: none)"),
            ),
            "an agent's predicted states (agent -> neighbours)",
            check=_plan_rows,
        ),
        Kind(
            "event",
            Event,
            (Field("event", Text(), "start | end | handover"), STEP, Field("detail", Mapping(), "details")),
            "a mission event (plant)",
            from_agent=False,
        ),
    ]
)

Message = Measurement | EstimateReport | Truth | Control | PlanBroadcast | Event


def encode(msg: Message, run: str = "") -> bytes:
    """Serialise a message of :data:`KINDS`, bound to flight ``run`` when given."""
    return KINDS.encode(msg, run)


def decode(payload: bytes, cls: type, expect: Expect, key_agent: str | None = None) -> Message:
    """Decode and validate one message of class ``cls`` of :data:`KINDS`; raises WireError."""
    return KINDS.decode(payload, cls, expect, key_agent)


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


def position(step: int, prior: bool) -> tuple[int, int]:
    """Where a message stands in its sender's stream: (step, 0 for a prior plan else 1).
    A sender sends each position once."""
    return (step, 0 if prior else 1)


def order(msg: Message) -> tuple[int, int]:
    """:func:`position` of a message."""
    return position(msg.step, isinstance(msg, PlanBroadcast) and msg.prior)


class StepWindow:
    """Admits each (kind, agent) stream's message of a position (:func:`order`) once, the
    first to arrive, and only for steps near the receiver's own clock.

    ``clock()`` is the newest step the receiver knows the mission to be at (-1: none yet,
    then every step is admitted).  A message more than ``behind`` steps before it is
    ``out_of_window`` (late, or a replay), and so is one more than ``ahead`` steps after it
    (no genuine sender is ahead of the plant's clock by more than the latency between two
    of its messages); a second message of a position is a ``duplicate``.  So a flood of
    well-formed messages on one sender's key, past, present or future, keeps at most
    ``2 (behind + ahead + 1)`` positions per stream (prior and solved of each step) and
    never displaces a message admitted before it.  (A monotonic gate would not do: one
    forged message far ahead would shut out every genuine one until the mission caught up
    with it.)
    """

    def __init__(self, clock: Callable[[], int], behind: int, ahead: int) -> None:
        self._clock = clock
        self.behind, self.ahead = behind, ahead
        self._seen: dict[tuple[type, str], set[tuple[int, int]]] = {}
        self._lock = threading.Lock()

    def screen(self, cls: type, agent: str, pos: tuple[int, int]) -> str | None:
        """Why a message of ``cls`` from ``agent`` at ``pos`` would not be admitted (None: it
        would be, if valid); cheap, for before the payload is validated."""
        now = self._clock()
        if now >= 0 and not now - self.behind <= pos[0] <= now + self.ahead:
            return "out_of_window"
        with self._lock:
            return "duplicate" if pos in self._seen.get((cls, agent), ()) else None

    def admit(self, msg: Message) -> str | None:
        """None if ``msg`` (valid) is admitted and its position taken, else the reason not."""
        pos = order(msg)
        refused = self.screen(type(msg), getattr(msg, "agent", ""), pos)
        if refused is not None:
            return refused
        with self._lock:
            seen = self._seen.setdefault((type(msg), getattr(msg, "agent", "")), set())
            if pos in seen:  # taken by another thread since screen()
                return "duplicate"
            seen.add(pos)
            while len(seen) > 2 * (self.behind + self.ahead + 1):  # two positions a step
                seen.discard(min(seen))  # the oldest: outside the window once the clock runs
        return None


def receive(
    payload: bytes,
    cls: type,
    expect: Expect,
    rejects: RejectCounter,
    key_agent: str | None = None,
    gate: StepWindow | None = None,
    registry: Registry = KINDS,
) -> Message | None:
    """What every subscriber does with a sample: decode and validate it and, with ``gate``,
    admit it only once and near the receiver's clock; a rejected payload is counted under
    its kind's name and gives None."""
    name = registry.of(cls).name
    try:
        raw = _unpack(payload)
        kind = registry.check_header(raw, cls, expect)  # another flight's is wrong_run, whatever its step
        # a flood of well-formed copies costs little: refused before validating the rest
        step = raw.get("step")
        if gate is not None and isinstance(step, int) and key_agent is not None:
            early = gate.screen(cls, key_agent, position(step, raw.get("prior") is True))
            if early is not None:
                raise WireError(early, str(step))
        msg = registry.decode_fields(raw, kind, expect, key_agent)
    except WireError as exc:
        rejects.reject(name, exc)
        return None
    refused = gate.admit(msg) if gate is not None else None
    if refused is not None:
        rejects.reject(name, WireError(refused, str(msg.step)))
        return None
    return msg
