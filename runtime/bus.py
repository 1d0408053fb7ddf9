"""Zenoh sessions from a small config, the key space of a run, and the shared bus flags.

Defaults suit one machine: peer mode on 127.0.0.1 with multicast scouting off; the plant
listens on ``tls/127.0.0.1:7447`` and every other peer connects to it and learns the rest
of the mesh by gossip.  ``--mode client --connect tls/HOST:7447`` goes through a router.

Secure by default: every link is mutual TLS with the deployment's certificates
(runtime/pki.py, ``--pki DIR``); ``--insecure`` is plain TCP for debugging only and says so
at every start.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import zenoh

from common.errors import SetupError
from runtime.acl import access_control
from runtime.pki import DEFAULT_PKI_DIR, PKI_ENV, Credentials, pki_dir, tls_config
from runtime.query_limits import query_limits
from runtime.succession import Claim, Vote
from runtime.wire import KINDS

DEFAULT_PORT = 7447
MODES = ("peer", "client", "router")


def endpoint(host: str, port: int, secure: bool = True) -> str:
    """``tls/HOST:PORT`` (or ``tcp/`` when insecure)."""
    return f"{'tls' if secure else 'tcp'}/{host}:{port}"


DEFAULT_ENDPOINT = endpoint("127.0.0.1", DEFAULT_PORT)


class BusError(SetupError):
    """The bus cannot be opened (bad endpoint, unreachable router)."""


@dataclass(frozen=True)
class BusConfig:
    """How a process joins the Zenoh network."""

    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    run: str = "mission"
    """Key prefix: all keys live under ``formation/<run>/``."""
    lease_ms: int = 1000
    """Transport lease: how soon a hung peer is declared gone (ms)."""
    tls: Credentials | None = None
    """This process's certificate, key and the CA; None: plain TCP (``--insecure``)."""
    connect_timeout_s: float = 60.0
    """A client retries its router (from 250 ms, doubling to 2 s) this long before it gives
    up (s); a peer opens at once and keeps retrying its endpoints with Zenoh's defaults
    (from 1 s, doubling to 4 s; the scenario fetch then times out)."""
    zenoh_file: str | None = None
    """A Zenoh config file (JSON5) to start from (``--zenoh-config``); ours is set over it."""
    zenoh_settings: tuple[tuple[str, str], ...] = ()
    """(key, JSON5 value) set last, over everything (``--zenoh-cfg KEY:VALUE``)."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode: must be one of {MODES}, got {self.mode!r}")
        if not self.run or any(c in self.run for c in "/*$?#"):
            raise ValueError(f"run: {self.run!r} must be a non-empty name without / * $ ? #")
        for ep in (*self.connect, *self.listen):
            if "/" not in ep:
                raise ValueError(f"endpoint {ep!r} must look like tls/HOST:PORT")
            wanted = "tls" if self.tls else "tcp"
            if ep.partition("/")[0] != wanted:
                how = "mutual TLS" if self.tls else "--insecure"
                raise ValueError(f"endpoint {ep!r}: this process speaks {wanted} ({how})")
        if self.mode == "client" and not self.connect:
            raise ValueError("connect: client mode needs a router endpoint (--connect tcp/HOST:PORT)")

    def zenoh_config(self) -> zenoh.Config:
        """Zenoh's config: the file if given, then this process's settings, then the
        ``zenoh_settings`` (as zenoh's own tools take ``--config FILE`` and ``--cfg``)."""
        conf = self._base()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        conf.insert_json5("scouting/gossip/enabled", "true")
        # every peer passes on what it knows of the others, so a peer back from a partition
        # hears of each one again from every neighbour, not only from the one it heard first
        conf.insert_json5("scouting/gossip/multihop", "true")
        conf.insert_json5("transport/link/tx/lease", json.dumps(self.lease_ms))
        if self.connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
            if self.mode == "client":  # a lossy link or a router not up yet: retry, then give up
                retry = {"period_init_ms": 250, "period_max_ms": 2000, "period_increase_factor": 2}
                conf.insert_json5("connect/retry", json.dumps(retry))
                conf.insert_json5("connect/timeout_ms", json.dumps(int(self.connect_timeout_s * 1000)))
        if self.listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        elif self.mode == "peer":
            conf.insert_json5(
                "listen/endpoints", json.dumps([endpoint("127.0.0.1", 0, self.tls is not None)])
            )
        if self.tls is not None:
            conf.insert_json5("transport/link/tls", json.dumps(tls_config(self.tls)))
            if self.tls.session_id is not None:  # the one session its certificate may speak from
                conf.insert_json5("id", json.dumps(self.tls.session_id))
            acl = access_control(
                self.tls.agents, behind_router=self.mode == "client", session_ids=dict(self.tls.session_ids)
            )
            conf.insert_json5("access_control", json.dumps(acl))
            if self.mode != "client":  # a client's one link is its router's, which limits each source
                conf.insert_json5("downsampling", json.dumps(query_limits(self.tls.agents)))
        for key, value in self.zenoh_settings:
            try:
                conf.insert_json5(key, value)
            except zenoh.ZError as exc:
                raise ValueError(f"--zenoh-cfg {key}:{value}: Zenoh refused it ({exc})") from None
        return conf

    def _base(self) -> zenoh.Config:
        if self.zenoh_file is None:
            return zenoh.Config()
        try:
            return zenoh.Config.from_file(self.zenoh_file)
        except zenoh.ZError as exc:
            raise ValueError(f"--zenoh-config {self.zenoh_file}: not a Zenoh config ({exc})") from None


class Keys:
    """The key expressions of one run (see docs/protocol.md)."""

    def __init__(self, run: str) -> None:
        self.prefix = f"formation/{run}"

    def of(self, kind: type, agent: str) -> str:
        """The key an agent's messages of class ``kind`` travel on (``measurement/f1``)."""
        return f"{self.prefix}/{KINDS.of(kind).name}/{agent}"

    def plans_held(self, agent: str) -> str:
        """Where ``agent`` answers for the plans it still holds (``plans/f1?step=k``): a key
        of its own, not ``plan/f1``, since a queryable on the key a session publishes on
        cost every put about 0.4 ms a step (bench/mission.py)."""
        return f"{self.prefix}/plans/{agent}"

    def history(self, kind: type, source: str) -> str:
        """Where ``source`` answers for what it put of class ``kind`` (runtime/history.py;
        ``source`` ``*``: every agent's, as the plant answers)."""
        return f"{self.prefix}/history/{KINDS.of(kind).name}/{source}"

    def every(self, kind: type) -> str:
        """Every agent's messages of class ``kind`` (``control/*``)."""
        return self.all(KINDS.of(kind).name)

    def alive(self, name: str) -> str:
        return f"{self.prefix}/alive/{name}"

    def leader(self, claim: Claim) -> str:
        """The liveliness token of a claim to lead: ``leader/<agent>/<term>``."""
        return f"{self.prefix}/leader/{claim.agent}/{claim.term}"

    @property
    def leaders(self) -> str:
        """Every claim to lead."""
        return f"{self.prefix}/leader/*/*"

    def claim_of(self, key: str) -> Claim | None:
        """The claim a ``leader/<agent>/<term>`` token stands for (None: not one)."""
        parsed = self._token_of("leader", key)
        return None if parsed is None else Claim(parsed[1], parsed[0])

    def vote_scopes(self, term: int) -> tuple[str, ...]:
        """The votes a view that follows a leader of ``term`` must not miss (what its votes'
        liveliness mirror asks for, runtime/liveliness.py): those that admit the next term.
        Bounded by the number of agents, however many terms an insider votes."""
        return (f"{self.prefix}/vote/*/{term}",)

    def claim_scopes(self, term: int) -> tuple[str, ...]:
        """The claims a view that follows a leader of ``term`` must not miss (what its
        claims' liveliness mirror asks for): those of that term and of the next.  Bounded by
        the number of agents, however many terms an insider claims."""
        return (f"{self.prefix}/leader/*/{term}", f"{self.prefix}/leader/*/{term + 1}")

    def vote(self, vote: Vote) -> str:
        """The liveliness token of a vacancy vote: ``vote/<agent>/<term>``."""
        return f"{self.prefix}/vote/{vote.agent}/{vote.term}"

    @property
    def votes(self) -> str:
        """Every vacancy vote."""
        return f"{self.prefix}/vote/*/*"

    def vote_of(self, key: str) -> Vote | None:
        """The vote a ``vote/<agent>/<term>`` token stands for (None: not one)."""
        parsed = self._token_of("vote", key)
        return None if parsed is None else Vote(parsed[1], parsed[0])

    def _token_of(self, topic: str, key: str) -> tuple[str, int] | None:
        """(agent, term) of a ``<topic>/<agent>/<term>`` token: the term 1-9 ASCII digits
        (``str.isdigit`` alone admits "²", which ``int`` refuses); None otherwise."""
        rest = str(key).removeprefix(f"{self.prefix}/{topic}/")
        agent, _, term = rest.partition("/")
        if not (agent and 0 < len(term) <= 9 and term.isascii() and term.isdigit()):
            return None
        return agent, int(term)

    def all(self, topic: str) -> str:
        """Every name under ``topic`` (message kinds: use :meth:`every`)."""
        return f"{self.prefix}/{topic}/*"

    @property
    def scenario(self) -> str:
        return f"{self.prefix}/scenario"

    @property
    def event(self) -> str:
        return f"{self.prefix}/event"

    @property
    def metrics(self) -> str:
        return f"{self.prefix}/metrics"

    def last_segment(self, key: str) -> str:
        """The agent (or process) id at the end of a key expression."""
        return str(key).rsplit("/", 1)[-1]


def direct(callback: Callable[[zenoh.Sample], None]) -> zenoh.handlers.Callback:
    """A subscriber callback run on Zenoh's receiving thread rather than on a Python thread
    of its own: one thread hand-off less per message, -10 % of a 10-agent mission's CPU
    (docs/results.md).  Only for short callbacks that never block or call back into Zenoh
    (decode, store, notify): a slow one holds up that link's reception.
    """
    return zenoh.handlers.Callback(callback, indirect=False)


PULL_CAPACITY = 1 << 16
"""Samples a pulled subscriber's FIFO channel holds before Zenoh's receiving thread waits
for room (a FIFO never drops): minutes of a ten-agent flight's traffic."""


@dataclass(frozen=True)
class PulledSubscriber:
    """A subscriber read on its owner's thread, in batches (:meth:`drain`): no Python runs
    on Zenoh's receiving threads for it.  On a machine the processes keep busy, a callback
    there costs the receiving thread many times its own work, the interpreter's state
    brought back into cache on a core another process just left (docs/results.md)."""

    subscriber: zenoh.Subscriber
    callback: Callable[[zenoh.Sample], object]

    @classmethod
    def declare(
        cls,
        session: zenoh.Session,
        key: str,
        callback: Callable[[zenoh.Sample], object],
        keep: int | None = None,
    ) -> PulledSubscriber:
        """Subscribe to ``key``; its samples wait in a FIFO channel, or, with ``keep``, in a
        ring of the ``keep`` newest (older ones dropped: never a wait for room)."""
        handler = (
            zenoh.handlers.FifoChannel(PULL_CAPACITY) if keep is None else zenoh.handlers.RingChannel(keep)
        )
        return cls(session.declare_subscriber(key, handler), callback)

    def drain(self) -> int:
        """Hand every sample waiting to the callback, in order; how many there were."""
        taken = 0
        while (sample := self.subscriber.try_recv()) is not None:
            self.callback(sample)
            taken += 1
        return taken


ZENOH_RUNTIME = "(rx: (worker_threads: 4), tx: (worker_threads: 2), net: (worker_threads: 2))"
"""Zenoh's thread pools (its ``ZENOH_RUNTIME`` variable; one set in the environment wins):
twice its defaults of 2 receiving, 1 sending and 1 network thread.  With the defaults, a
peer whose link to f2 closed on lease expiry while f2 was cut off heard nothing from
anyone (no Python thread busy, the main loop waiting for a measurement the plant had
sent) until about 1 s after f2's link was back: the network lab's 20 cuts of f2 in real
time cost the leader 40 fail-safe ticks or more in 6 of 7 flights; with these, 0-2 ticks in
8 of 8 (docs/reliability.md).  Suspected, not seen (py-spy cannot unwind Zenoh's library):
the close runs on one of these threads and waits on the unreachable socket (10 s
SO_LINGER in zenoh-link-tls).  Read once, when the first session opens."""


@contextlib.contextmanager
def open_session(config: BusConfig) -> Iterator[zenoh.Session]:
    """A Zenoh session for a ``with`` block, always closed at its end.

    A client retries its router for ``connect_timeout_s`` (a lossy link, a router starting
    late); one that never answers raises :class:`BusError` naming the endpoint.  A close
    that times out (a link too lossy to say goodbye on) is one warning, not a traceback:
    the process is leaving anyway.
    """
    os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)
    try:
        session = zenoh.open(config.zenoh_config())
    except zenoh.ZError as exc:
        if config.mode == "client" and not any(_reachable(ep, 0.5) for ep in config.connect):
            waited = f"{config.connect_timeout_s:g} s"
            raise BusError(
                f"router {', '.join(config.connect)} is not reachable (tried for {waited})"
            ) from None
        raise BusError(f"cannot open the Zenoh session ({config.mode}): {exc}") from None
    try:
        yield session
    finally:
        try:
            session.close()
        except zenoh.ZError as exc:
            logging.getLogger(__name__).warning("the Zenoh session did not close cleanly: %s", exc)


@dataclass(frozen=True)
class Impostor:
    """A link whose remote session holds ``identity``'s bound session id under the
    certificate of ``certificate`` (common name), from ``locator``."""

    identity: str
    certificate: str
    locator: str

    def __str__(self) -> str:
        return (
            f"{self.identity}'s session id is held by a session with the certificate of "
            f"{self.certificate!r} ({self.locator}): {self.identity} cannot join while it is in the mesh"
        )


def impostors(session: zenoh.Session, session_ids: dict[str, str]) -> list[Impostor]:
    """The links of ``session`` whose remote id is a bound identity's but whose certificate
    names another (Zenoh admits one session per id, and does not tie an id to a
    certificate: such a session locks the identity out; docs/security.md)."""
    by_id = {zid: identity for identity, zid in session_ids.items()}
    found = []
    for link in session.info.links():
        identity, name = by_id.get(str(link.zid)), link.auth_identifier
        if identity is not None and name is not None and name != identity:
            found.append(Impostor(identity, name, str(link.dst)))
    return found


def _reachable(ep: str, timeout_s: float = 2.0) -> bool:
    """Whether a tcp or tls endpoint accepts TCP connections (other protocols are left to Zenoh)."""
    proto, _, addr = ep.partition("/")
    if proto not in ("tcp", "tls"):
        return True
    host, _, port = addr.rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            return True
    except (OSError, ValueError):
        return False


def wait_listening(ep: str, timeout_s: float, alive: Callable[[], bool] | None = None) -> bool:
    """Wait until a tcp endpoint accepts connections; False after ``timeout_s``, or as
    soon as ``alive()`` says the process that would listen is gone."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if _reachable(ep, timeout_s=0.5):
            return True
        if alive is not None and not alive():
            return False
        time.sleep(0.02)
    return False


def add_bus_arguments(parser: argparse.ArgumentParser, *, listen_default: tuple[str, ...] = ()) -> None:
    """The bus flags every process shares."""
    group = parser.add_argument_group("bus (Zenoh)")
    group.add_argument("--mode", choices=MODES, default="peer", help="Zenoh session mode")
    group.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to connect to, repeatable (default for peers: {DEFAULT_ENDPOINT})",
    )
    group.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help="endpoint to listen on, repeatable"
        + (f" (default: {', '.join(listen_default)})" if listen_default else ""),
    )
    group.add_argument(
        "--multicast-scouting", action="store_true", help="find peers by UDP multicast (off by default)"
    )
    group.add_argument("--run", default="mission", help="run name: the key prefix formation/<run>/")
    group.add_argument("--lease-ms", type=int, default=1000, help="Zenoh transport lease (ms)")
    group.add_argument(
        "--connect-timeout",
        type=float,
        default=60.0,
        metavar="S",
        help="how long a client retries its router before it gives up (s, default 60)",
    )
    add_zenoh_arguments(group)
    add_security_arguments(group)
    parser.set_defaults(_listen_default=listen_default)


def add_zenoh_arguments(group: argparse._ActionsContainer) -> None:
    """``--zenoh-config FILE`` and ``--zenoh-cfg KEY:VALUE``: every process's, and
    ``formation up``'s, which hands them on to each child (:func:`zenoh_flags`)."""
    group.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help="a Zenoh config file (JSON5) to start from; this process's own settings are set over it",
    )
    group.add_argument(
        "--zenoh-cfg",
        action="append",
        default=[],
        type=zenoh_setting,
        metavar="KEY:VALUE",
        help="a Zenoh setting, set last (JSON5 value), repeatable, e.g. "
        "--zenoh-cfg 'transport/link/tx/queue/congestion_control/drop/wait_before_drop:2000'",
    )


def zenoh_flags(args: argparse.Namespace) -> tuple[str, ...]:
    """The ``--zenoh-config`` / ``--zenoh-cfg`` flags ``args`` were given, to hand on."""
    config = ("--zenoh-config", str(Path(args.zenoh_config).resolve())) if args.zenoh_config else ()
    return config + tuple(flag for k, v in args.zenoh_cfg for flag in ("--zenoh-cfg", f"{k}:{v}"))


def zenoh_setting(text: str) -> tuple[str, str]:
    """``KEY:VALUE`` -> (key, JSON5 value), as zenohd's ``--cfg`` takes it."""
    key, sep, value = text.partition(":")
    if not sep or not key or not value:
        raise argparse.ArgumentTypeError(f"not KEY:VALUE like scouting/multicast/enabled:false: {text!r}")
    return key, value


def add_security_arguments(group: argparse._ActionsContainer) -> None:
    """``--pki DIR`` and ``--insecure``, for every process and ``formation up``."""
    group.add_argument(
        "--pki",
        metavar="DIR",
        help=f"certificates of the deployment (formation pki); default ${PKI_ENV} or ./{DEFAULT_PKI_DIR}",
    )
    group.add_argument(
        "--insecure",
        action="store_true",
        help="plain TCP, no certificates: for debugging only, never deployed",
    )


def credentials_from_args(args: argparse.Namespace, identity: str) -> Credentials | None:
    """``identity``'s certificate from ``--pki`` (None with ``--insecure``); raises PkiError."""
    if args.insecure:
        return None
    return Credentials.of(identity, pki_dir(args.pki))


def bus_config_from_args(args: argparse.Namespace, identity: str) -> BusConfig:
    """A BusConfig for process ``identity`` from the flags of :func:`add_bus_arguments`;
    raises ValueError, or PkiError when its certificate is missing."""
    tls = credentials_from_args(args, identity)
    secure = tls is not None
    listen = tuple(
        args.listen or (ep.replace("tls/", "tcp/") if not secure else ep for ep in args._listen_default)
    )
    connect = tuple(args.connect or ())
    is_hub = bool(args._listen_default)  # the plant listens; everyone else connects to it
    if not connect and args.mode != "router" and not is_hub:
        connect = (endpoint("127.0.0.1", DEFAULT_PORT, secure),)
    return BusConfig(
        mode=args.mode,
        connect=connect,
        listen=listen if args.mode != "client" else (),
        multicast_scouting=args.multicast_scouting,
        run=args.run,
        lease_ms=args.lease_ms,
        tls=tls,
        connect_timeout_s=args.connect_timeout,
        zenoh_file=args.zenoh_config,
        zenoh_settings=tuple(args.zenoh_cfg),
    )
