"""The scaffold of every process (plant, logger, agent): logging, signals, the scenario,
one Zenoh session and everything declared on it, and one table from error to exit code.

A process body gets a :class:`ProcessContext`; whatever it declares through it (or hands
to ``ctx.resources``) is undeclared in reverse order when the body returns or raises, and
the session is closed last, the way zenoh-python's examples hold them in ``with`` blocks.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Any, TypeVar

import zenoh

from common import scenario as scn
from common.errors import USAGE_EXIT, SetupError
from common.scenario_cli import overrides_from_args
from runtime import wire
from runtime.blas import single_threaded_blas
from runtime.bus import BusConfig, Keys, PulledSubscriber, bus_config_from_args, direct, open_session
from runtime.history import SentHistory
from runtime.lifecycle import ignore_stop_signals, setup_logging, stop_on_signals
from runtime.receiver import Receiver
from runtime.scenario_service import fetch_scenario, new_run_nonce

T = TypeVar("T")

EXIT_CODES: tuple[tuple[type[BaseException], int, str], ...] = (
    (scn.ScenarioError, USAGE_EXIT, "scenario error: "),
    (SetupError, USAGE_EXIT, ""),
    (TimeoutError, USAGE_EXIT, ""),
    (ValueError, USAGE_EXIT, ""),  # flags that do not make a valid config
)
"""(exception, exit code, message prefix), first match wins: every entry point's bad input
is one line and exit 2, never a traceback."""


def exit_code(exc: BaseException) -> tuple[int, str] | None:
    """(exit code, one-line message) for an error of :data:`EXIT_CODES`, else None."""
    for cls, code, prefix in EXIT_CODES:
        if isinstance(exc, cls):
            return code, f"{prefix}{exc}"
    return None


def guarded(report: Callable[[str], None], body: Callable[[], int]) -> int:
    """Run ``body``; an error of :data:`EXIT_CODES` is reported in one line and its code returned."""
    try:
        return body()
    except Exception as exc:
        known = exit_code(exc)
        if known is None:
            raise
        report(known[1])
        return known[0]


def cli_exit_code(prog: str, body: Callable[[], int]) -> int:
    """For ``__main__`` blocks: errors before logging is set up go to stderr as ``prog: ...``."""
    return guarded(lambda text: print(f"{prog}: {text}", file=sys.stderr), body)


def process_main(
    prog: str,
    parser: argparse.ArgumentParser,
    identity: Callable[[argparse.Namespace], str],
    body: Callable[[ProcessContext, argparse.Namespace], int],
    argv: list[str] | None = None,
    serves: bool = False,
    check: Callable[[argparse.Namespace, scn.Scenario], None] | None = None,
) -> int:
    """A process's ``main``: parse ``argv`` (the flags of add_bus_arguments and
    add_scenario_arguments, and ``--verbose``) and :func:`run_process` ``body`` as process
    ``identity(args)`` (its certificate's name and its log label); flags that do not make a
    valid config, or a missing certificate, are one line and exit 2."""
    args = parser.parse_args(argv)
    single_threaded_blas()

    def start() -> int:
        name = identity(args)
        return run_process(
            name,
            bus_config_from_args(args, name),
            lambda ctx: body(ctx, args),
            scenario_file=args.scenario,
            overrides=overrides_from_args(args),
            verbose=args.verbose,
            serves=serves,
            check=None if check is None else (lambda scenario: check(args, scenario)),
        )

    code = cli_exit_code(prog, start)
    ignore_stop_signals()
    return code


@dataclass
class ProcessContext:
    """What a process body works with; ``resources`` closes everything it holds, in reverse."""

    name: str
    log: logging.Logger
    stop: threading.Event
    session: zenoh.Session
    keys: Keys
    scenario: scn.Scenario
    bus: BusConfig
    resources: contextlib.ExitStack
    run_nonce: str
    """This flight's identity: every message carries it, one of another flight is rejected."""

    @cached_property
    def registry(self) -> wire.Registry:
        """The message kinds of this flight's vehicle (runtime/wire/messages.py ``kinds``)."""
        return wire.kinds(self.scenario.layout)

    def encode(self, msg: wire.Message) -> bytes:
        """``msg`` on the wire, bound to this flight."""
        return self.registry.encode(msg, run=self.run_nonce)

    def hold(self, resource: T) -> T:
        """Keep a Zenoh declaration (or any context manager) until the process ends."""
        return self.resources.enter_context(resource)  # type: ignore[arg-type]

    def subscribe(self, key: str, callback: Callable[[zenoh.Sample], None]) -> zenoh.Subscriber:
        """A subscriber whose short callback runs on Zenoh's receiving thread (bus.direct)."""
        return self.hold(self.session.declare_subscriber(key, direct(callback)))

    def subscribe_pulled(self, key: str, callback: Callable[[zenoh.Sample], None]) -> PulledSubscriber:
        """A subscriber whose samples wait in a Zenoh channel until the caller's thread
        hands them to ``callback`` (:meth:`PulledSubscriber.drain`)."""
        pulled = PulledSubscriber.declare(self.session, key, callback)
        self.hold(pulled.subscriber)
        return pulled

    def receiver(self, expect: wire.Expect, rejects: wire.RejectCounter) -> Receiver:
        """How this process takes samples in (runtime/receiver.py), against ``expect``."""
        return Receiver(self.keys, expect, rejects, self.registry)

    def publisher(self, key: str) -> zenoh.Publisher:
        return self.hold(self.session.declare_publisher(key))

    def serve_history(self, history: SentHistory, kind: type, source: str) -> None:
        """Answer for what ``history`` holds of ``source``'s messages of class ``kind``
        (``source`` ``*``: every agent's) on ``history/<kind>/<source>``."""
        name = wire.KINDS.of(kind).name
        self.hold(
            self.session.declare_queryable(self.keys.history(kind, source), lambda q: history.answer(q, name))
        )

    def token(self, key: str) -> zenoh.LivelinessToken:
        return self.hold(self.session.liveliness().declare_token(key))

    def on_close(self, callback: Callable[[], Any]) -> None:
        """Call ``callback`` when the process ends (before what was held before it)."""
        self.resources.callback(callback)


def run_process(
    name: str,
    bus: BusConfig,
    body: Callable[[ProcessContext], int],
    *,
    scenario: scn.Scenario | None = None,
    scenario_file: str | None = None,
    overrides: dict[str, Any] | None = None,
    verbose: bool = False,
    serves: bool = False,
    check: Callable[[scn.Scenario], None] | None = None,
) -> int:
    """Set up logging and signals, load ``scenario_file`` (or use ``scenario``), open the
    session and run ``body``; returns its exit code, or the code of :data:`EXIT_CODES` for
    bad input.  The process that ``serves`` the scenario (the plant) makes the flight's
    nonce; every other fetches it, and the scenario too unless it has one of its own.
    ``check`` validates the scenario as soon as it is known (a local one before any wait)."""
    log = setup_logging(name, verbose)
    stop = stop_on_signals()
    if bus.tls is None:
        log.warning("INSECURE: plain TCP without certificates; anyone on the network can fly this mission")

    def inner() -> int:
        local = scenario or (scn.load(scenario_file, overrides) if scenario_file else None)
        if local is not None and check is not None:
            check(local)  # before waiting on any peer
        keys = Keys(bus.run)
        with contextlib.ExitStack() as resources:
            session = resources.enter_context(open_session(bus))
            if serves:
                if local is None:
                    raise ValueError("the serving process needs a scenario")
                flown, nonce = local, new_run_nonce()
            else:
                fetched, nonce = fetch_scenario(session, keys, stop)
                flown = local or fetched
                if check is not None:
                    check(flown)
            ctx = ProcessContext(name, log, stop, session, keys, flown, bus, resources, nonce)
            return body(ctx)

    return guarded(log.error, inner)
