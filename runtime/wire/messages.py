"""The message kinds: a frozen dataclass per kind and its declaration in :func:`kinds`.

Each kind is declared once, as a :class:`Kind` in a :class:`Registry`: its dataclass (a
:class:`Message`) and the codec of each field.  Encoding, decoding with validation, the
flight log's JSON record and its JSON Schema are all derived from that one declaration, so
adding a kind is a dataclass and an entry (docs/protocol.md lists the fields).

The states' and inputs' sizes and names are the flight's vehicle's (common/layout.py): a
process speaks ``kinds(scenario.layout)``; :data:`KINDS` is the plane's.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from common.layout import PLANAR, Layout
from runtime.wire.codecs import (
    SCHEMA_VERSION,
    ClaimRef,
    Codec,
    Flag,
    Integer,
    LaterRows,
    Mapping,
    Names,
    Number,
    Readings,
    RelativeReadings,
    Rows,
    Sigma,
    StateIndices,
    Tally,
    Text,
    Vector,
    WireError,
    expect_kind,
    unpack,
)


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
        if not (isinstance(self.cls, type) and issubclass(self.cls, Message)):
            raise TypeError(f"kind {self.name}: {self.cls!r} is not a wire Message dataclass")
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
class Message:
    """What every message kind's dataclass is: a kind is a subclass and a :class:`Kind`."""


@dataclass(frozen=True)
class AgentStep(Message):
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
    ahead: np.ndarray = field(default_factory=lambda: np.zeros((0, PLANAR.nu)))
    """(rows, nu) N, N m: the plan's inputs from step + 1 on."""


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
class Event(Message):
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

    def encode(self, msg: Message, run: str = "") -> bytes:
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
        raw = unpack(payload)
        return self.decode_fields(raw, self.check_header(raw, cls, expect), expect, key_agent)

    def check_header(self, raw: dict[str, Any], cls: type, expect: Expect) -> Kind:
        """The kind of ``cls``, if ``raw`` is of that kind and of this flight (raises WireError)."""
        kind = self.of(cls)
        expect_kind(raw, kind.name)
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

    def record(self, msg: Message, dt_s: float) -> tuple[str, str | None, float, dict[str, Any]]:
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


@functools.cache
def kinds(layout: Layout) -> Registry:
    """Every message kind, its states and inputs sized and named for ``layout``'s vehicle
    (6 states and 2 inputs in the plane, 12 and 4 in space): one registry per layout."""
    state = Vector(layout.state_names, layout.state_units)
    squared = tuple(f"({u})^2" for u in layout.state_units)
    inputs = Vector(layout.input_names, layout.input_units)
    return Registry(_declarations(layout, state, Vector(layout.state_names, squared), inputs))


def _declarations(layout: Layout, state: Vector, squared: Vector, inputs: Vector) -> list[Kind]:
    return [
        Kind(
            "measurement",
            Measurement,
            (
                AGENT,
                STEP,
                TIME,
                Field(
                    "observed", StateIndices(layout.state_names), "the states read, in the order of values"
                ),
                Field("values", Readings(layout.nx), "the readings at t_s, in the observed states' units"),
                Field("deadline_s", Number(), "how long the plant waits for this step's control (s)"),
                Field(
                    "held_s",
                    Number(),
                    "since the plant had the previous control (s; < 0: none)",
                ),
                Field(
                    "relative",
                    RelativeReadings(layout.dim),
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
                Field("state", state, "the agent's estimate of its state at t_s"),
                Field("covariance_diag", squared, "diagonal of its covariance"),
                Field("innovation", Readings(layout.nx), "reading minus its prediction, per observed state"),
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
                Field("state", state, "ground truth at t_s"),
                Field("control", inputs, "input applied over the interval before t_s (saturated)"),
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
                Field("u", inputs, "input for the interval from t_s"),
                Field("solve_s", Number(), "solver wall time (s)"),
                Field("iterations", Integer(), "solver iterations"),
                Field("success", Flag(), "false: the safe fallback"),
                Field(
                    "ahead",
                    LaterRows(layout.input_names, layout.input_units, "ahead_rows"),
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
                Field(
                    "states", Rows(layout.state_names, layout.state_units), "predicted states, row 0 at t_s"
                ),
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


KINDS = kinds(PLANAR)
"""The plane's message kinds (the paper's vehicle)."""


def encode(msg: Message, run: str = "") -> bytes:
    """Serialise a message of :data:`KINDS`, bound to flight ``run`` when given."""
    return KINDS.encode(msg, run)


def decode(payload: bytes, cls: type, expect: Expect, key_agent: str | None = None) -> Message:
    """Decode and validate one message of class ``cls`` of :data:`KINDS`; raises WireError."""
    return KINDS.decode(payload, cls, expect, key_agent)
