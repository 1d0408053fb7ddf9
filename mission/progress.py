"""Live progress of a mission for ``formation up``: one bar redrawn in place on a terminal,
plain periodic lines otherwise (CI logs), from the truth the plant publishes."""

from __future__ import annotations

import sys
import threading
import time
from typing import TextIO

import numpy as np
import zenoh

from common import scenario as scn
from runtime import wire
from runtime.bus import Keys

BAR_WIDTH = 24
PLAIN_EVERY_S = 2.0


class Progress:
    """Steps done / total, simulated time, real-time factor, live leader RMSE, deadline misses."""

    def __init__(self, scenario: scn.Scenario, stream: TextIO = sys.stderr) -> None:
        self.scenario = scenario
        self.stream = stream
        self.tty = stream.isatty()
        self._expect = wire.Expect(frozenset(scenario.agents.ids))
        self._registry = wire.kinds(scenario.layout)
        self._position = list(scenario.layout.position)
        self._reference = scenario.reference.trajectory()
        self._lock = threading.Lock()
        self._step = 0
        self._sq_err = 0.0
        self._samples = 0
        self._misses = 0
        self._t0: float | None = None
        self._last_plain = 0.0

    def on_truth(self, sample: zenoh.Sample) -> None:
        try:
            msg = self._registry.decode(sample.payload.to_bytes(), wire.Truth, self._expect)
        except wire.WireError:
            return  # the logger counts bad payloads; the progress bar only shows
        with self._lock:
            if self._t0 is None:
                self._t0 = time.monotonic()
            self._step = max(self._step, msg.step)
            self._misses += msg.failsafe
            if msg.agent == self.scenario.leader:
                err = msg.state[self._position] - self._reference.position(msg.t_s)
                self._sq_err += float(np.dot(err, err))
                self._samples += 1

    def line(self) -> str:
        with self._lock:
            total = self.scenario.time.steps
            sim_s = self._step * self.scenario.time.dt_s
            wall = time.monotonic() - self._t0 if self._t0 is not None else 0.0
            rtf = sim_s / wall if wall > 0 else 0.0
            rmse = np.sqrt(self._sq_err / self._samples) if self._samples else float("nan")
            filled = round(BAR_WIDTH * self._step / total) if total else 0
            bar = "#" * filled + "-" * (BAR_WIDTH - filled)
            return (
                f"[{bar}] step {self._step}/{total}  t {sim_s:5.2f} s  {rtf:4.1f}x real time  "
                f"leader RMSE {rmse:.2e} m  misses {self._misses}"
            )

    def tick(self, final: bool = False) -> None:
        """Redraw (terminal) or print a line every few seconds (not a terminal)."""
        now = time.monotonic()
        if self.tty:
            print("\r" + self.line(), end="\n" if final else "", file=self.stream, flush=True)
        elif final or now - self._last_plain >= PLAIN_EVERY_S:
            self._last_plain = now
            print(self.line(), file=self.stream, flush=True)


def subscribe(session: zenoh.Session, keys: Keys, progress: Progress) -> zenoh.Subscriber:
    return session.declare_subscriber(keys.every(wire.Truth), progress.on_truth)
