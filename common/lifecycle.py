"""Process plumbing shared by every entry point: logging and graceful stop on signals."""

from __future__ import annotations

import logging
import signal
import sys
import threading

import zenoh


def setup_logging(name: str, verbose: bool = False) -> logging.Logger:
    """One line per event on stderr, prefixed with the process name.

    Also shortens the GIL switch interval: Zenoh delivers samples on its own threads, and
    with the default 5 ms a busy main thread would hold every callback up that long.
    """
    sys.setswitchinterval(0.0005)
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format=f"%(asctime)s {name} %(levelname)s %(message)s",
        datefmt="%H:%M:%S",
        stream=sys.stderr,
    )
    zenoh.init_log_from_env_or("error")
    return logging.getLogger(name)


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM: loops finish their step, close and exit 0."""
    stop = threading.Event()

    def handler(signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop
