"""A deployment's public-key infrastructure: one CA, one certificate per process identity.

``formation pki`` writes into a directory (default ``./pki``, or ``$QUAD_FORMATION_PKI``):
``ca.pem`` (the CA certificate every process trusts), ``ca.key``, and ``<identity>.pem`` /
``<identity>.key`` for each identity (the plant, the logger, each agent id, the router and
a read-only ``observer``).  Keys are EC P-256 and written 0600; a certificate's common
name is its identity, which is what Zenoh's access control keys rules on.  Every
certificate serves both ways (server and client authentication, SAN 127.0.0.1, ::1,
localhost and the identity's own name), since a peer both listens and connects.

Every identity but the observer is also bound to one Zenoh session id (:func:`session_id`,
derived from its certificate): access control admits its messages only from a session
with both its certificate and that id, and Zenoh admits no second session with an id
already in the mesh, so a copied certificate cannot speak beside the process it was
issued to (docs/security.md).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import hashlib
import ipaddress
import json
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from common import names
from common.acl import access_control
from common.errors import SetupError

PKI_ENV = "QUAD_FORMATION_PKI"
DEFAULT_PKI_DIR = Path("pki")
VALID_DAYS = 365
CA_NAME = "quad-formation deployment CA"


class PkiError(SetupError):
    """A certificate or key this process needs is missing or unreadable."""


def pki_dir(explicit: str | Path | None = None) -> Path:
    """``--pki DIR``, else ``$QUAD_FORMATION_PKI``, else ``./pki``."""
    if explicit:
        return Path(explicit)
    return Path(os.environ.get(PKI_ENV) or DEFAULT_PKI_DIR)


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
    """(identity, Zenoh session id) of every single-session identity with a certificate."""

    @property
    def session_id(self) -> str | None:
        """This identity's bound Zenoh session id (None: the observer, any number of sessions)."""
        return dict(self.session_ids).get(self.identity)

    @staticmethod
    def of(identity: str, directory: Path) -> Credentials:
        """``identity``'s files in ``directory``; raises PkiError naming what is missing."""
        creds = Credentials(
            identity, directory / "ca.pem", directory / f"{identity}.pem", directory / f"{identity}.key"
        )
        missing = [p for p in (creds.ca, creds.certificate, creds.key) if not p.is_file()]
        if missing:
            raise PkiError(
                f"no certificate for {identity!r}: {', '.join(map(str, missing))} missing "
                f"(make them with `formation pki --out {directory}`, or pass --insecure to debug without TLS)"
            )
        agents = deployment_agents(directory)
        bound = tuple(
            (ident, session_id(directory / f"{ident}.pem"))
            for ident in identities(agents)
            if ident in single_session(agents) and (directory / f"{ident}.pem").is_file()
        )
        return dataclasses.replace(creds, agents=agents, session_ids=bound)


def session_id(certificate: Path) -> str:
    """The Zenoh session id of the process holding ``certificate``: the first 128 bits of
    the certificate's SHA-256, as up to 32 hex digits (Zenoh's ``id``: no leading zero)."""
    return hashlib.sha256(certificate.read_bytes()).hexdigest()[:32].lstrip("0")


def single_session(agents: tuple[str, ...]) -> tuple[str, ...]:
    """The identities that run as exactly one process: every one but the read-only observer."""
    return tuple(i for i in identities(agents) if i != names.OBSERVER)


DEPLOYMENT_FILE = "deployment.json"


def deployment_agents(directory: Path) -> tuple[str, ...]:
    """The agent ids the deployment's certificates were made for (raises PkiError)."""
    try:
        return tuple(json.loads((directory / DEPLOYMENT_FILE).read_text())["agents"])
    except (OSError, ValueError, KeyError, TypeError):
        raise PkiError(
            f"{directory / DEPLOYMENT_FILE}: missing or unreadable (make it with `formation pki`)"
        ) from None


def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, 0o600)


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _load_ca(directory: Path) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    cert = x509.load_pem_x509_certificate((directory / "ca.pem").read_bytes())
    key = serialization.load_pem_private_key((directory / "ca.key").read_bytes(), password=None)
    return cert, key  # type: ignore[return-value]


def _new_ca(directory: Path, now: dt.datetime) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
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
    _write_key(directory / "ca.key", key)
    _write_cert(directory / "ca.pem", cert)
    return cert, key


def issue(directory: Path, identity: str, hosts: tuple[str, ...] = ()) -> Credentials:
    """Sign a certificate for ``identity`` with the directory's CA (the identity's name,
    localhost, 127.0.0.1, ::1 and ``hosts`` as its alternative names)."""
    ca_cert, ca_key = _load_ca(directory)
    now = dt.datetime.now(dt.UTC)
    key = _key()
    names: list[x509.GeneralName] = [x509.DNSName(identity), x509.DNSName("localhost")]
    names += [x509.IPAddress(ipaddress.ip_address(a)) for a in ("127.0.0.1", "::1")]
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(identity))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=VALID_DAYS))
        .add_extension(x509.SubjectAlternativeName(names), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
            critical=False,
        )
        .sign(ca_key, hashes.SHA256())
    )
    _write_key(directory / f"{identity}.key", key)
    _write_cert(directory / f"{identity}.pem", cert)
    return Credentials.of(identity, directory)


def identities(agents: tuple[str, ...]) -> tuple[str, ...]:
    """Every process identity of a deployment of ``agents``: one certificate each."""
    return (names.PLANT, names.LOGGER, names.ROUTER, names.OBSERVER, *agents)


def make_pki(directory: Path, agents: tuple[str, ...], hosts: tuple[str, ...] = ()) -> list[Credentials]:
    """A CA in ``directory`` (kept if there is one: adding identities never re-keys the
    others), a certificate for each identity of :func:`identities` that has none, and
    ``deployment.json``: the agent ids (merged with those already there) that access
    control is generated from."""
    directory.mkdir(parents=True, exist_ok=True)
    os.chmod(directory, 0o700)
    if not (directory / "ca.pem").is_file():
        _new_ca(directory, dt.datetime.now(dt.UTC))
    known = deployment_agents(directory) if (directory / DEPLOYMENT_FILE).is_file() else ()
    merged = [*known, *(a for a in agents if a not in known)]
    (directory / DEPLOYMENT_FILE).write_text(json.dumps({"agents": merged}, indent=1) + "\n")
    out = []
    for identity in identities(agents):
        if (directory / f"{identity}.pem").is_file() and (directory / f"{identity}.key").is_file():
            out.append(Credentials.of(identity, directory))
        else:
            out.append(issue(directory, identity, hosts))
    write_router_config(directory)
    return out


ROUTER_CONFIG = "router.json5"


def write_router_config(directory: Path) -> Path:
    """``router.json5`` beside the certificates: the router's bound session id and the
    deployment's access control (with every identity's session id), for a zenohd router
    (``zenohd -c router.json5``, docker-compose): those depend on the certificates, so
    they are made with them, never copied into a file of the repository."""
    router = Credentials.of(names.ROUTER, directory)
    config = {
        "id": router.session_id,
        "access_control": access_control(router.agents, session_ids=dict(router.session_ids)),
    }
    path = directory / ROUTER_CONFIG
    path.write_text(json.dumps(config, indent=1) + "\n")
    return path
