"""The wire schema: msgpack maps with a schema version, validated on receipt.

By concern: :mod:`runtime.wire.codecs` (the value of each field, and the envelope: version,
size, msgpack), :mod:`runtime.wire.messages` (the kinds: a :class:`Message` dataclass each,
declared once in :func:`kinds`, sized for a vehicle's layout (:data:`KINDS`: the plane's),
from which encoding, validated decoding, the flight log's record and its JSON Schema all
derive) and :mod:`runtime.wire.admission` (what a receiver lets in: :func:`receive`,
:class:`StepWindow`, :class:`RejectCounter`).  This package is their public face:
``from common import wire`` and ``wire.decode(...)``.

:func:`decode` turns bytes into a frozen message or raises :class:`WireError` with a short
machine-readable reason; receivers count the reasons and carry on.
"""

from runtime.wire.admission import RejectCounter, StepWindow, order, position, receive
from runtime.wire.codecs import (  # the codecs a new kind is mostly made of; the rest: runtime.wire.codecs
    MAX_PAYLOAD_BYTES,
    SCHEMA_VERSION,
    Flag,
    Integer,
    Mapping,
    Number,
    Rows,
    Text,
    Vector,
    WireError,
    decode_document,
    encode_document,
)
from runtime.wire.messages import (
    AGENT,
    KINDS,
    STEP,
    TIME,
    AgentSample,
    AgentStep,
    Control,
    EstimateReport,
    Event,
    Expect,
    Field,
    Kind,
    Measurement,
    Message,
    PlanBroadcast,
    Registry,
    Truth,
    decode,
    encode,
    kinds,
)

__all__ = [
    "AGENT",
    "KINDS",
    "MAX_PAYLOAD_BYTES",
    "SCHEMA_VERSION",
    "STEP",
    "TIME",
    "AgentSample",
    "AgentStep",
    "Control",
    "EstimateReport",
    "Event",
    "Expect",
    "Field",
    "Flag",
    "Integer",
    "Kind",
    "Mapping",
    "Measurement",
    "Message",
    "Number",
    "PlanBroadcast",
    "Registry",
    "RejectCounter",
    "Rows",
    "StepWindow",
    "Text",
    "Truth",
    "Vector",
    "WireError",
    "decode",
    "decode_document",
    "encode",
    "encode_document",
    "kinds",
    "order",
    "position",
    "receive",
]
