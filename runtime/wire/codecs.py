"""The wire's values: one codec per kind of field, and the envelope every payload travels in.

A payload is a msgpack map with ``v`` (:data:`SCHEMA_VERSION`) and ``kind``, at most
:data:`MAX_PAYLOAD_BYTES`.  Scalars travel as msgpack float64 and arrays as msgpack ``bin``
of little-endian float64 (row-major), so every value survives the round trip exactly;
arrays as raw bytes decode ~30x faster than as lists of floats, and an agent reads several
plans a step.  Each codec encodes, decodes with validation (raising :class:`WireError`),
writes the flight log's JSON value and describes itself as JSON Schema.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from common.layout import PLANAR

SCHEMA_VERSION = 4
MAX_PAYLOAD_BYTES = 1 << 20
MAX_PLAN_ROWS = 10_000
MAX_STEP = 10**9
MAX_TEXT = 64


class WireError(ValueError):
    """A payload that is not a valid message; ``reason`` is a short counter key."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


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
    """Distinct indices of the vehicle's states (1 to all of them) in a chosen order; the
    flight log writes their names (``["y", "z", "phi", "dphi"]``)."""

    names: tuple[str, ...] = PLANAR.state_names
    """The vehicle's state names (common/layout.py)."""

    def encode(self, name: str, value: tuple[int, ...]) -> dict[str, Any]:
        return {name: [int(i) for i in value]}

    def decode(self, raw: dict[str, Any], name: str) -> tuple[int, ...]:
        value = raw.get(name)
        nx = len(self.names)
        if not isinstance(value, list) or not 1 <= len(value) <= nx:
            raise WireError("bad_field", name)
        if any(isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < nx for i in value):
            raise WireError("bad_field", name)
        if len(set(value)) != len(value):
            raise WireError("bad_field", name)
        return tuple(value)

    def record(self, value: tuple[int, ...]) -> Any:
        return [self.names[i] for i in value]

    def schema(self, description: str) -> dict[str, Any]:
        return {
            "type": "array",
            "items": {"type": "string", "enum": list(self.names)},
            "description": description,
        }


@dataclass(frozen=True)
class Readings:
    """1 to ``most`` float64 values (the vehicle's state count) whose meaning another field
    gives (a measurement's rows)."""

    most: int = PLANAR.nx

    def encode(self, name: str, value: np.ndarray) -> dict[str, Any]:
        return {name: _floats(value)}

    def decode(self, raw: dict[str, Any], name: str) -> np.ndarray:
        value = raw.get(name)
        if not isinstance(value, bytes) or not 1 <= len(value) // _F64.itemsize <= self.most:
            raise WireError("bad_size" if isinstance(value, bytes) else "bad_field", name)
        return _array_from(value, name, len(value) // _F64.itemsize)

    def record(self, value: np.ndarray) -> Any:
        return [float(v) for v in value]

    def schema(self, description: str) -> dict[str, Any]:
        return {"type": "array", "items": {"type": "number"}, "description": description}


@dataclass(frozen=True)
class RelativeReadings:
    """A map from another agent's id to a reading of it, ``size`` float64 each: (range m,
    bearing rad) in the plane (16 bytes), (range m, azimuth rad, elevation rad) in space
    (24 bytes); missing is empty, at most 256 entries, ranges >= 0."""

    size: int = 2
    MAX_ENTRIES = 256

    @property
    def names(self) -> tuple[str, ...]:
        """Each reading's entries, as the flight log writes them."""
        return ("range_m", "bearing_rad") if self.size == 2 else ("range_m", "azimuth_rad", "elevation_rad")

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
            out[key] = _array_from(reading, name, self.size)
            if out[key][0] < 0:
                raise WireError("bad_field", name)
        return out

    def record(self, value: dict[str, np.ndarray]) -> Any:
        return {k: {n: float(x) for n, x in zip(self.names, v, strict=True)} for k, v in value.items()}

    def schema(self, description: str) -> dict[str, Any]:
        units = ("m",) + ("rad",) * (self.size - 1)
        reading = _named_schema(self.names, units, {"type": "number"}, "one reading")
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


# -- the envelope --------------------------------------------------------------------------
def encode_document(kind: str, body: dict[str, Any], run: str = "") -> bytes:
    """A free-form document (scenario reply, metrics) wrapped with the schema version and,
    when given, the flight ``run`` it belongs to, as every message is."""
    head: dict[str, Any] = {"v": SCHEMA_VERSION, "kind": kind} | ({"run": run} if run else {})
    return msgpack.packb(head | {"body": body}, use_bin_type=True)


def decode_document(payload: bytes, kind: str) -> dict[str, Any]:
    """Inverse of :func:`encode_document`; raises WireError."""
    raw = unpack(payload)
    expect_kind(raw, kind)
    body = raw.get("body")
    if not isinstance(body, dict):
        raise WireError("bad_field", "body is not a map")
    return body


def unpack(payload: bytes) -> dict[str, Any]:
    """The map in ``payload``, of this schema version and size (raises WireError)."""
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


def expect_kind(raw: dict[str, Any], kind: str) -> None:
    """Raise WireError unless ``raw`` is of ``kind``."""
    if raw.get("kind") != kind:
        raise WireError("wrong_kind", f"expected {kind}, got {str(raw.get('kind'))[:20]!r}")
