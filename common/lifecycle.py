"""Process plumbing shared by every entry point: logging and graceful stop on signals."""

from __future__ import annotations

import logging
import re
import signal
import sys
import threading
import time
from collections.abc import Callable

import zenoh

from common.bus import BusError
from common.scenario import ScenarioError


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


def exit_code_on_bad_input(log: logging.Logger, body: Callable[[], int]) -> int:
    """Run a process body; a bad scenario, an unusable bus or a missing peer is one error
    line and exit code 2, never a traceback."""
    try:
        return body()
    except ScenarioError as exc:
        log.error("scenario error: %s", exc)
        return 2
    except (BusError, TimeoutError) as exc:
        log.error("%s", exc)
        return 2


def cli_exit_code(prog: str, body: Callable[[], int]) -> int:
    """For ``__main__`` blocks: flags or files that do not make a valid config exit 2 with
    one line on stderr (before logging is set up)."""
    try:
        return body()
    except ScenarioError as exc:
        print(f"{prog}: scenario error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
