"""The deployment's PKI (runtime/pki.py): one directory per identity, and the checks every
process makes of its own credentials before it opens a session."""

from __future__ import annotations

import datetime as dt
import hashlib
import os
import shutil
import threading
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec

from runtime import pki
from runtime.pki import CA_DIR, Credentials, PkiError, identities, make_pki, session_id

AGENTS = ("leader", "f1", "f2")


@pytest.fixture(scope="module")
def deployment(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("pki")
    make_pki(root, AGENTS)
    return root


def _copy(deployment: Path, tmp_path: Path, identity: str) -> Path:
    """A copy of ``identity``'s directory to spoil (keeping its modes)."""
    here = tmp_path / identity
    shutil.copytree(deployment / identity, here)
    os.chmod(here, 0o700)
    return here


def test_every_identity_has_a_directory_of_its_own_and_none_holds_another_key(deployment: Path) -> None:
    for identity in identities(AGENTS):
        here = deployment / identity
        keys = sorted(p.name for p in here.glob("*.key"))
        assert keys == [f"{identity}.key"], identity
        assert (here / f"{identity}.key").stat().st_mode & 0o777 == 0o600
        assert here.stat().st_mode & 0o777 == 0o700
        creds = Credentials.of(identity, here)
        assert creds.agents == AGENTS and creds.certificate == here / f"{identity}.pem"
    assert sorted(p.name for p in (deployment / CA_DIR).glob("*.key")) == ["ca.key"]
    # the deployment's root resolves to the identity's own directory, never to the CA's
    assert Credentials.of("f1", deployment).key == deployment / "f1" / "f1.key"


def test_session_ids_come_from_the_certificates_der_and_every_directory_knows_them(deployment: Path) -> None:
    cert = x509.load_pem_x509_certificate((deployment / "f2" / "f2.pem").read_bytes())
    der = cert.public_bytes(serialization.Encoding.DER)
    assert session_id(deployment / "f2" / "f2.pem") == hashlib.sha256(der).hexdigest()[:32].lstrip("0")
    ids = dict(Credentials.of("leader", deployment).session_ids)
    assert ids["f2"] == session_id(deployment / "f2" / "f2.pem") and "observer" not in ids
    assert ids == dict(Credentials.of("plant", deployment).session_ids)


def test_making_it_again_keeps_every_key_and_adds_the_new_agent(tmp_path: Path) -> None:
    make_pki(tmp_path, AGENTS)
    before = (tmp_path / "f1" / "f1.key").read_bytes()
    make_pki(tmp_path, (*AGENTS, "f3"))
    assert (tmp_path / "f1" / "f1.key").read_bytes() == before
    assert Credentials.of("f1", tmp_path).agents == (*AGENTS, "f3")
    assert dict(Credentials.of("f1", tmp_path).session_ids)["f3"] == session_id(tmp_path / "f3" / "f3.pem")


def test_a_ca_made_without_its_key_signs_every_identity_and_never_writes_the_key(tmp_path: Path) -> None:
    """``keep_ca_key=False`` (the compose pki service): every identity is checked good
    against the CA certificate, no ``ca.key`` exists anywhere, making it again with the
    same agents changes nothing, and a new agent is refused by name (no key to sign it)."""
    made = make_pki(tmp_path, AGENTS, keep_ca_key=False)
    assert {c.identity for c in made} == set(identities(AGENTS))
    assert list(tmp_path.rglob("*ca.key")) == []
    for identity in identities(AGENTS):
        Credentials.of(identity, tmp_path)  # checked: signed by the CA, key matching, perms
    before = {f: f.read_bytes() for f in tmp_path.rglob("*.pem")}
    make_pki(tmp_path, AGENTS, keep_ca_key=False)
    assert {f: f.read_bytes() for f in tmp_path.rglob("*.pem")} == before
    with pytest.raises(PkiError, match="f3 have no certificate and the CA's key is not in"):
        make_pki(tmp_path, (*AGENTS, "f3"))


def test_two_makers_at_once_leave_one_ca_that_signed_everything(tmp_path: Path) -> None:
    errors: list[BaseException] = []

    def make() -> None:
        try:
            make_pki(tmp_path, AGENTS)
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=make) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    for identity in identities(AGENTS):
        Credentials.of(identity, tmp_path)  # each checks its signature against the one CA


def test_the_old_flat_layout_is_refused_with_the_fix(tmp_path: Path) -> None:
    (tmp_path / "ca.key").write_text("old")
    with pytest.raises(PkiError, match="older layout"):
        make_pki(tmp_path, AGENTS)


def _reissue(here: Path, identity: str, *, common_name: str, days: float, signer: ec.EllipticCurvePrivateKey):
    """``identity``'s certificate re-made with another name, validity or signer (its own key)."""
    key = serialization.load_pem_private_key((here / f"{identity}.key").read_bytes(), password=None)
    now = dt.datetime.now(dt.UTC)
    ca = x509.load_pem_x509_certificate((here / "ca.pem").read_bytes())
    name = x509.Name([x509.NameAttribute(x509.oid.NameOID.COMMON_NAME, common_name)])
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(ca.subject)
        .public_key(key.public_key())  # type: ignore[arg-type]
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(days=abs(days) + 1))
        .not_valid_after(now + dt.timedelta(days=days))
        .sign(signer, hashes.SHA256())
    )
    (here / f"{identity}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _ca_key(deployment: Path) -> ec.EllipticCurvePrivateKey:
    key = serialization.load_pem_private_key((deployment / CA_DIR / "ca.key").read_bytes(), password=None)
    assert isinstance(key, ec.EllipticCurvePrivateKey)
    return key


def _one_line(here: Path, identity: str = "f1") -> str:
    with pytest.raises(PkiError) as caught:
        Credentials.of(identity, here)
    message = str(caught.value)
    assert "\n" not in message
    return message


def test_an_expired_certificate_is_named_with_its_date_and_the_fix(deployment: Path, tmp_path: Path) -> None:
    here = _copy(deployment, tmp_path, "f1")
    _reissue(here, "f1", common_name="f1", days=-2, signer=_ca_key(deployment))
    message = _one_line(here)
    assert f"{here / 'f1.pem'}: the certificate expired on" in message and "formation pki" in message


def test_a_certificate_naming_another_identity_is_refused(deployment: Path, tmp_path: Path) -> None:
    here = _copy(deployment, tmp_path, "f1")
    _reissue(here, "f1", common_name="f2", days=30, signer=_ca_key(deployment))
    assert "the certificate is 'f2''s, not 'f1''s" in _one_line(here)


def test_a_certificate_of_another_ca_is_refused(deployment: Path, tmp_path: Path) -> None:
    here = _copy(deployment, tmp_path, "f1")
    _reissue(here, "f1", common_name="f1", days=30, signer=ec.generate_private_key(ec.SECP256R1()))
    assert "not signed by the CA of" in _one_line(here)


def test_a_key_that_is_not_the_certificates_is_refused(deployment: Path, tmp_path: Path) -> None:
    here = _copy(deployment, tmp_path, "f1")
    shutil.copy(deployment / "f2" / "f2.key", here / "f1.key")
    os.chmod(here / "f1.key", 0o600)
    assert f"{here / 'f1.key'}: not the key of" in _one_line(here)


@pytest.mark.parametrize(
    ("target", "mode", "needle"), [("key", 0o644, "chmod 600"), ("dir", 0o755, "chmod 700")]
)
def test_keys_or_directories_open_to_others_are_refused(
    deployment: Path, tmp_path: Path, target: str, mode: int, needle: str
) -> None:
    here = _copy(deployment, tmp_path, "f1")
    os.chmod(here / "f1.key" if target == "key" else here, mode)
    message = _one_line(here)
    assert f"{mode:04o}" in message and needle in message


def test_a_directory_holding_another_identitys_key_is_refused(deployment: Path, tmp_path: Path) -> None:
    here = _copy(deployment, tmp_path, "f1")
    shutil.copy(deployment / CA_DIR / "ca.key", here / "ca.key")
    assert "holds ca.key beside f1.key" in _one_line(here)


def test_a_missing_certificate_names_the_files_and_how_to_make_them(tmp_path: Path) -> None:
    message = _one_line(tmp_path / "nowhere", "leader")
    assert "no certificate for 'leader'" in message and "formation pki" in message and "--insecure" in message


def test_checks_take_the_clock_they_are_given(deployment: Path) -> None:
    later = dt.datetime.now(dt.UTC) + dt.timedelta(days=pki.VALID_DAYS + 1)
    with pytest.raises(PkiError, match="expired on"):
        Credentials.of("leader", deployment, now=later)
