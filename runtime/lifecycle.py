"""Process plumbing shared by every entry point: logging, graceful stop on signals, CPU time."""

from __future__ import annotations

import logging
import re
import signal
import sys
import threading
import time
from pathlib import Path

import zenoh


def setup_logging(name: str, verbose: bool = False) -> logging.Logger:
    """One line per event on stderr, prefixed with the process name.

    Also shortens the GIL switch interval: Zenoh delivers samples on its own threads, and
    with the default 5 ms a busy main thread would hold every callback up that long.
    """
    sys.setswitchinterval(0.0005)
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format=f"%(asctime)s.%(msecs)03d {name} %(levelname)s %(message)s",
        datefmt="%H:%M:%S",
        stream=sys.stderr,
    )
    zenoh.init_log_from_env_or("error")
    return logging.getLogger(name)


class CpuMeter:
    """This process's CPU time (all its threads: solver, Zenoh, callbacks) over the steps it
    flew; logged at the end, so a mission's CPU budget can be read process by process."""

    def __init__(self) -> None:
        self._start_s: float | None = None

    def start(self) -> None:
        """Mark the first step (later calls do nothing)."""
        if self._start_s is None:
            self._start_s = time.process_time()

    def summary(self, steps: int) -> str:
        """``cpu 3.10 s, 15.5 ms a step`` since :meth:`start`, or ``cpu n/a`` before it."""
        if self._start_s is None or steps <= 0:
            return "cpu n/a"
        used = time.process_time() - self._start_s
        return f"cpu {used:.2f} s, {used / steps * 1e3:.2f} ms a step"

    @staticmethod
    def per_process(logs: Path) -> dict[str, float | None]:
        """Each process's ``ms a step`` from the ``<name>.log`` files in ``logs`` (None where
        a log has no figure)."""
        return {p.stem: CpuMeter.ms_per_step(p.read_text(errors="replace")) for p in logs.glob("*.log")}

    @staticmethod
    def ms_per_step(log_text: str) -> float | None:
        """The ``ms a step`` figure a process's log ends with (benches read it), else None."""
        found = _CPU_LINE.findall(log_text)
        return float(found[-1]) if found else None


_CPU_LINE = re.compile(r"cpu [0-9.]+ s, ([0-9.]+) ms a step")


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM: loops finish their step, close and exit 0."""
    stop = threading.Event()

    def handler(signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


def ignore_stop_signals() -> None:
    """For a process whose work is done and whose sessions are closed: a SIGINT or SIGTERM
    from now on is met by the exit already under way.  Python's finalisation puts the
    default action back for a signal it handles, so a SIGTERM in the last moments (Compose
    stopping everything as the logger exits) killed a finished agent with -15; an ignored
    signal stays ignored."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
