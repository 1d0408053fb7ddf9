"""What every subscriber does with a sample, written once: its sender read from the key,
then :func:`runtime.wire.receive` (validated, admitted once, a refusal counted)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import zenoh

from runtime import wire
from runtime.bus import Keys

M = TypeVar("M", bound=wire.Message)


@dataclass(frozen=True)
class Receiver:
    """A process's receiving side: the keys its samples come on, what it expects of them
    and where it counts what it refuses."""

    keys: Keys
    expect: wire.Expect
    rejects: wire.RejectCounter
    registry: wire.Registry = wire.KINDS
    """The flight's message kinds (sized for its vehicle: ``wire.kinds``)."""

    def take(self, sample: zenoh.Sample, cls: type[M], gate: wire.StepWindow | None = None) -> M | None:
        """The message of ``cls`` in ``sample``, or None (refused and counted).  A kind sent by
        an agent must come from the agent its key names; ``gate`` admits each position once."""
        from_agent = wire.KINDS.of(cls).from_agent
        key_agent = self.keys.last_segment(str(sample.key_expr)) if from_agent else None
        msg = wire.receive(
            sample.payload.to_bytes(), cls, self.expect, self.rejects, key_agent, gate, self.registry
        )
        return msg  # type: ignore[return-value]  # receive gives the class it was asked for

    def callback(
        self, cls: type[M], on_message: Callable[[M], object], gate: wire.StepWindow | None = None
    ) -> Callable[[zenoh.Sample], None]:
        """A subscriber callback handing ``on_message`` each admitted message of ``cls``."""

        def on_sample(sample: zenoh.Sample) -> None:
            msg = self.take(sample, cls, gate)
            if msg is not None:
                on_message(msg)

        return on_sample
