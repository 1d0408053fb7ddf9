"""A deployment's public-key infrastructure: one CA, one directory per process identity.

``formation pki`` writes into a directory (default ``./pki``, or ``$QUAD_FORMATION_PKI``)::

    ca/ca.pem, ca/ca.key           the deployment's CA: only `formation pki` ever reads the key
    <identity>/ca.pem              the CA certificate, to trust
    <identity>/<identity>.pem      the identity's certificate
    <identity>/<identity>.key      its key (0600, in a 0700 directory)
    <identity>/deployment.json     the agent ids and every bound identity's session id
    router/router.json5            the router's session id, access control and query limits (zenohd -c)

A process is handed its own directory (``--pki pki/leader``, a compose volume
``./pki/leader:/pki``), or the deployment's root, from which it reads only its own
directory: nothing a process reads holds the CA's key or another identity's key, and a
process refuses a directory that does (:func:`Credentials.of`).

Keys are EC P-256; a certificate's common name is its identity, which is what Zenoh's
access control keys rules on.  Every certificate serves both ways (server and client
authentication, SAN 127.0.0.1, ::1, localhost and the identity's own name), since a peer
both listens and connects.

Every identity but the observer is also bound to one Zenoh session id (:func:`session_id`,
derived from its certificate's DER): access control admits its messages only from a
session with both its certificate and that id, and Zenoh admits no second session with an
id already in the mesh, so a copied certificate cannot speak beside the process it was
issued to (docs/security.md).

At start every process checks its own credentials (:func:`check`): its certificate names
it, is in its validity period and is signed by the CA it trusts; its key is the
certificate's and readable by its owner alone.  Each failure is one line naming the file
and the fix.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import fcntl
import hashlib
import ipaddress
import json
import os
import stat
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from common import names
from common.errors import SetupError
from runtime.acl import access_control
from runtime.query_limits import query_limits

PKI_ENV = "QUAD_FORMATION_PKI"
DEFAULT_PKI_DIR = Path("pki")
VALID_DAYS = 365
CA_NAME = "quad-formation deployment CA"
CA_DIR = "ca"
DEPLOYMENT_FILE = "deployment.json"
ROUTER_CONFIG = "router.json5"
LOCK_FILE = ".lock"


class PkiError(SetupError):
    """A certificate or key this process needs is missing, unreadable or not to be trusted."""


def pki_dir(explicit: str | Path | None = None) -> Path:
    """``--pki DIR``, else ``$QUAD_FORMATION_PKI``, else ``./pki``."""
    if explicit:
        return Path(explicit)
    return Path(os.environ.get(PKI_ENV) or DEFAULT_PKI_DIR)


def identity_dir(directory: Path, identity: str) -> Path:
    """Where ``identity``'s files are: ``directory/<identity>`` when ``directory`` is a
    deployment's root, else ``directory`` itself (an identity's own directory)."""
    own = directory / identity
    return own if own.is_dir() else directory


@dataclass(frozen=True)
class Credentials:
    """The files one process identity presents: the CA to trust, its certificate and key."""

    identity: str
    ca: Path
    certificate: Path
    key: Path
    agents: tuple[str, ...] = ()
    """The deployment's agent ids (``deployment.json``): what access control is built from."""
    session_ids: tuple[tuple[str, str], ...] = ()
    """(identity, Zenoh session id) of every single-session identity of the deployment."""

    @property
    def session_id(self) -> str | None:
        """This identity's bound Zenoh session id (None: the observer, any number of sessions)."""
        return dict(self.session_ids).get(self.identity)

    @staticmethod
    def of(identity: str, directory: Path, now: dt.datetime | None = None) -> Credentials:
        """``identity``'s credentials from its directory (see :func:`identity_dir`), checked
        (:func:`check`); raises PkiError naming the file and the fix."""
        creds = _located(identity, identity_dir(directory, identity), directory)
        check(creds, now or dt.datetime.now(dt.UTC))
        return creds


def _located(identity: str, here: Path, given: Path) -> Credentials:
    creds = Credentials(identity, here / "ca.pem", here / f"{identity}.pem", here / f"{identity}.key")
    missing = [p for p in (creds.ca, creds.certificate, creds.key) if not p.is_file()]
    if missing:
        raise PkiError(
            f"no certificate for {identity!r}: {', '.join(map(str, missing))} missing "
            f"(make them with `formation pki --out {given}`, or pass --insecure to debug without TLS)"
        )
    foreign = sorted(p.name for p in here.glob("*.key") if p.name != f"{identity}.key")
    if foreign:
        raise PkiError(
            f"{here}: holds {', '.join(foreign)} beside {identity}.key: a process is handed its own "
            f"key only (make the deployment again with `formation pki --out DIR` and pass DIR/{identity})"
        )
    agents, bound = deployment(here)
    return dataclasses.replace(creds, agents=agents, session_ids=tuple(sorted(bound.items())))


def deployment(directory: Path) -> tuple[tuple[str, ...], dict[str, str]]:
    """The agent ids and the bound session ids of ``directory/deployment.json``."""
    path = directory / DEPLOYMENT_FILE
    try:
        doc = json.loads(path.read_text())
        agents = tuple(str(a) for a in doc["agents"])
        bound = {str(k): str(v) for k, v in doc["session_ids"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        raise PkiError(f"{path}: missing or unreadable (make it with `formation pki`)") from None
    return agents, bound


def deployment_agents(directory: Path) -> tuple[str, ...]:
    """The agent ids a deployment's root (or an identity's directory) was made for."""
    here = directory / CA_DIR if (directory / CA_DIR).is_dir() else directory
    return deployment(here)[0]


def session_id(certificate: Path) -> str:
    """The Zenoh session id of the process holding ``certificate``: the first 128 bits of
    the SHA-256 of the certificate's DER (not of the file's bytes, which a re-encoding
    changes), as up to 32 hex digits (Zenoh's ``id``: no leading zero)."""
    der = _load_cert(certificate).public_bytes(serialization.Encoding.DER)
    return hashlib.sha256(der).hexdigest()[:32].lstrip("0")


def single_session(agents: tuple[str, ...]) -> tuple[str, ...]:
    """The identities that run as exactly one process: every one but the read-only observer."""
    return tuple(i for i in identities(agents) if i != names.OBSERVER)


def identities(agents: tuple[str, ...]) -> tuple[str, ...]:
    """Every process identity of a deployment of ``agents``: one certificate each."""
    return (names.PLANT, names.LOGGER, names.ROUTER, names.OBSERVER, *agents)


# --- the checks every process makes of its own credentials at start -----------------------


def check(creds: Credentials, now: dt.datetime) -> None:
    """Raise PkiError (one line: the file and the fix) unless ``creds`` can be trusted: the
    key readable by its owner alone in a directory closed to others, the certificate for
    this identity, valid at ``now``, signed by the CA and matching the key."""
    _private(creds.key)
    cert, ca = _load_cert(creds.certificate), _load_cert(creds.ca)
    renew = f"delete {creds.certificate} and {creds.key} and run `formation pki` again"
    common = _common_name(cert)
    if common != creds.identity:
        raise PkiError(
            f"{creds.certificate}: the certificate is {common!r}'s, not {creds.identity!r}'s "
            f"(hand this process {creds.identity}'s own directory)"
        )
    for what, c, path in (("certificate", cert, creds.certificate), ("CA certificate", ca, creds.ca)):
        if now < c.not_valid_before_utc:
            raise PkiError(
                f"{path}: the {what} is not valid before {c.not_valid_before_utc:%Y-%m-%d %H:%M} UTC"
            )
        if now > c.not_valid_after_utc:
            raise PkiError(
                f"{path}: the {what} expired on {c.not_valid_after_utc:%Y-%m-%d %H:%M} UTC ({renew})"
            )
    try:
        ca.public_key().verify(
            cert.signature, cert.tbs_certificate_bytes, ec.ECDSA(cert.signature_hash_algorithm)
        )
    except (InvalidSignature, TypeError, ValueError):
        raise PkiError(
            f"{creds.certificate}: not signed by the CA of {creds.ca} (a certificate of another "
            f"deployment: {renew})"
        ) from None
    if _public(_load_key(creds.key).public_key()) != _public(cert.public_key()):
        raise PkiError(f"{creds.key}: not the key of {creds.certificate} ({renew})")


def _private(key: Path) -> None:
    mode = key.stat().st_mode
    if mode & 0o077:
        raise PkiError(f"{key}: readable by others (mode {stat.S_IMODE(mode):04o}): chmod 600 {key}")
    directory = key.parent
    dmode = directory.stat().st_mode
    if dmode & 0o077:
        raise PkiError(
            f"{directory}: open to others (mode {stat.S_IMODE(dmode):04o}), and it holds {key.name}: "
            f"chmod 700 {directory}"
        )


def _load_cert(path: Path) -> x509.Certificate:
    try:
        return x509.load_pem_x509_certificate(path.read_bytes())
    except (OSError, ValueError) as exc:
        raise PkiError(f"{path}: not a readable PEM certificate ({exc})") from None


def _load_key(path: Path) -> ec.EllipticCurvePrivateKey:
    try:
        key = serialization.load_pem_private_key(path.read_bytes(), password=None)
    except (OSError, ValueError, TypeError) as exc:
        raise PkiError(f"{path}: not a readable PEM private key without a passphrase ({exc})") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise PkiError(f"{path}: not an EC private key")
    return key


def _public(key: object) -> bytes:
    return key.public_bytes(serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)  # type: ignore[attr-defined]


def _common_name(cert: x509.Certificate) -> str | None:
    attrs = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(attrs[0].value) if attrs else None


# --- making a deployment -------------------------------------------------------------------


def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _write_private_dir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    os.chmod(path, 0o700)
    return path


def _write_atomic(path: Path, data: bytes, mode: int) -> None:
    """Write ``path`` whole or not at all (a reader never sees half a file)."""
    tmp = path.with_name(f".{path.name}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(tmp, mode)
    os.replace(tmp, path)


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    _write_atomic(path, data, 0o600)


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    _write_atomic(path, cert.public_bytes(serialization.Encoding.PEM), 0o644)


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _load_ca(directory: Path) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    here = directory / CA_DIR
    return _load_cert(here / "ca.pem"), _load_key(here / "ca.key")


def _new_ca(
    directory: Path, now: dt.datetime, keep_key: bool
) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """A new CA into ``directory/ca``: its certificate, and its key only if ``keep_key``
    (else the key lives in this process's memory alone, for the identities it signs now)."""
    key = _key()
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(CA_NAME))
        .issuer_name(_name(CA_NAME))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=VALID_DAYS))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(False, False, False, False, False, True, True, False, False), critical=True
        )
        .sign(key, hashes.SHA256())
    )
    here = _write_private_dir(directory / CA_DIR)
    if keep_key:
        _write_key(here / "ca.key", key)
    _write_cert(here / "ca.pem", cert)
    return cert, key


def _issue(
    directory: Path,
    identity: str,
    hosts: tuple[str, ...],
    now: dt.datetime,
    ca: tuple[x509.Certificate, ec.EllipticCurvePrivateKey],
) -> None:
    """Sign a certificate for ``identity`` with the deployment's CA ``ca`` (the identity's
    name, localhost, 127.0.0.1, ::1 and ``hosts`` as its alternative names), into its
    directory."""
    ca_cert, ca_key = ca
    key = _key()
    alt: list[x509.GeneralName] = [x509.DNSName(identity), x509.DNSName("localhost")]
    alt += [x509.IPAddress(ipaddress.ip_address(a)) for a in ("127.0.0.1", "::1")]
    for host in hosts:
        try:
            alt.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            alt.append(x509.DNSName(host))
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(identity))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=VALID_DAYS))
        .add_extension(x509.SubjectAlternativeName(alt), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
            critical=False,
        )
        .sign(ca_key, hashes.SHA256())
    )
    here = _write_private_dir(directory / identity)
    _write_key(here / f"{identity}.key", key)
    _write_cert(here / f"{identity}.pem", cert)


@contextlib.contextmanager
def _locked(directory: Path) -> Iterator[None]:
    """Exclusive use of a deployment's root: two `formation pki` at once never mix CAs."""
    _write_private_dir(directory)
    with open(directory / LOCK_FILE, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _flat_layout(directory: Path) -> bool:
    return (directory / "ca.key").is_file()


def make_pki(
    directory: Path, agents: tuple[str, ...], hosts: tuple[str, ...] = (), *, keep_ca_key: bool = True
) -> list[Credentials]:
    """A CA in ``directory/ca`` (kept if there is one: adding identities never re-keys the
    others), a directory with a certificate for each identity of :func:`identities` that
    has none, and in each directory the CA certificate and ``deployment.json`` (the agent
    ids, merged with those already there, and every bound session id), from which access
    control is generated.  Holds the directory's lock throughout.  ``keep_ca_key=False``:
    a new CA's key is never written (it signs this call's identities, then is gone: the
    deployment cannot grow later without a new CA); identities missing under a CA whose key
    is not there are a PkiError naming them."""
    if _flat_layout(directory):
        raise PkiError(
            f"{directory}: an older layout with every key in one directory (ca.key beside the "
            f"identities'); move it away and run `formation pki --out {directory}` again"
        )
    with _locked(directory):
        now = dt.datetime.now(dt.UTC)
        ca = None if (directory / CA_DIR / "ca.pem").is_file() else _new_ca(directory, now, keep_ca_key)
        known = deployment_agents(directory) if (directory / CA_DIR / DEPLOYMENT_FILE).is_file() else ()
        merged = (*known, *(a for a in agents if a not in known))
        everyone = identities(merged)
        missing = [
            i
            for i in everyone
            if not ((directory / i / f"{i}.pem").is_file() and (directory / i / f"{i}.key").is_file())
        ]
        if missing and ca is None:
            if not (directory / CA_DIR / "ca.key").is_file():
                raise PkiError(
                    f"{directory}: {', '.join(missing)} have no certificate and the CA's key is not in "
                    f"{directory / CA_DIR} (made without it): make the deployment again in a new directory"
                )
            ca = _load_ca(directory)
        for identity in missing:
            _issue(directory, identity, hosts, now, ca)
        bound = {i: session_id(directory / i / f"{i}.pem") for i in single_session(merged)}
        doc = (json.dumps({"agents": list(merged), "session_ids": bound}, indent=1) + "\n").encode()
        ca_pem = (directory / CA_DIR / "ca.pem").read_bytes()
        for here in (directory / CA_DIR, *(directory / i for i in everyone)):
            _write_atomic(here / DEPLOYMENT_FILE, doc, 0o644)
            if here.name != CA_DIR:
                _write_atomic(here / "ca.pem", ca_pem, 0o644)
        write_router_config(directory / names.ROUTER)
        return [Credentials.of(i, directory, now) for i in identities(agents)]


def tls_config(creds: Credentials) -> dict[str, object]:
    """Zenoh's ``transport/link/tls`` for mutual TLS with ``creds`` (listen and connect alike:
    a peer does both)."""
    cert, key = str(creds.certificate), str(creds.key)
    return {
        "root_ca_certificate": str(creds.ca),
        "listen_certificate": cert,
        "listen_private_key": key,
        "connect_certificate": cert,
        "connect_private_key": key,
        "enable_mtls": True,
        "verify_name_on_connect": True,
    }


ROUTER_MOUNT = Path("/pki")
"""Where the router's container mounts its directory (docker-compose.yml): the paths in
router.json5 are there."""
ROUTER_LISTEN = "tls/0.0.0.0:7447"


def write_router_config(directory: Path) -> Path:
    """``router.json5`` in the router's directory: the whole configuration of a zenohd
    router in a container that mounts that directory at :data:`ROUTER_MOUNT` (``zenohd -c
    /pki/router.json5``, docker-compose; one file, so no argument of the container's
    command holds a space for an unquoted ``$@`` to split): its bound session id, its
    listener, mutual TLS with its certificate, multicast scouting off, and the deployment's
    access control with every identity's session id, and the query limits per client
    (runtime/query_limits.py).  Those depend on the certificates, so
    they are made with them, never copied into a file of the repository."""
    agents, bound = deployment(directory)
    mounted = Credentials(
        names.ROUTER,
        ROUTER_MOUNT / "ca.pem",
        ROUTER_MOUNT / f"{names.ROUTER}.pem",
        ROUTER_MOUNT / f"{names.ROUTER}.key",
    )
    config = {
        "id": bound[names.ROUTER],
        "mode": "router",
        "listen": {"endpoints": [ROUTER_LISTEN]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tls": tls_config(mounted)}},
        "access_control": access_control(agents, session_ids=bound),
        "downsampling": query_limits(agents),
    }
    path = directory / ROUTER_CONFIG
    _write_atomic(path, (json.dumps(config, indent=1) + "\n").encode(), 0o644)
    return path
