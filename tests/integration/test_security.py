"""Only who may, may: the mission over mutual TLS against a program with no certificate."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from common import scenario as scn
from common.bus import BusConfig, endpoint, open_session
from common.pki import Credentials, pki_dir
from mission.closed_loop import run_closed_loop
from tests.integration.conftest import observer

pytestmark = pytest.mark.integration

ATTACKER = ("-m", "lab.attacker")


@pytest.mark.parametrize("how", ["tcp", "tls-without-client-certificate"])
def test_an_outsider_without_a_certificate_gets_no_session_reads_nothing_and_changes_nothing(
    spawn, unhurried: Path, tmp_path: Path, how: str
) -> None:
    """It floods forged controls, plans, measurements, end events and a leader token for
    the whole flight; the flight equals a clean single-process run to 1e-9."""
    report = tmp_path / "outsider.json"
    procs: list[subprocess.Popen] = []

    def attack(mission, port: int, run: str) -> None:
        proto = "tcp" if how == "tcp" else "tls"
        extra = [] if how == "tcp" else ["--ca", str(pki_dir() / "ca.pem")]
        cmd = [sys.executable, *ATTACKER, f"{proto}/127.0.0.1:{port}", run, "8", str(report), *extra]
        procs.append(subprocess.Popen(cmd))
        _start_under_attack(port, run)

    run = _fly_attacked(spawn, unhurried, attack, procs)
    outcome = json.loads(report.read_text())
    assert outcome["sent"] > 1000, outcome  # it really tried
    assert outcome["received"] == 0 and outcome["peers"] == 0, outcome
    _assert_clean(run, unhurried)


OVERRIDES = ("--noise", "both", "--seed", "3", "--duration", "8")


def _start_under_attack(port: int, run: str, then=None) -> None:
    """Start the mission (the plant waits for the observer) and, once it flies, ``then()``."""
    started = threading.Event()
    with observer(port, run) as (session, ready):
        sub = session.declare_subscriber(f"formation/{run}/truth/leader", lambda _s: started.set())
        ready()
        assert started.wait(60), "the mission never started"
        sub.undeclare()
    if then is not None:
        then()


def _fly_attacked(spawn, unhurried: Path, attack, procs: list[subprocess.Popen]):
    try:
        run = spawn("peer", OVERRIDES, during=attack, scenario_file=unhurried)
        procs[0].wait(60)
    finally:
        for p in procs:
            p.kill()
            p.wait()
    assert all(code == 0 for code in run.codes.values()), run.codes
    return run


def _assert_clean(run, unhurried: Path) -> None:
    clean = scn.load(unhurried, overrides={"noise.kind": "both", "seed": 3, "time.duration_s": 8.0})
    reference = run_closed_loop(clean)
    for agent in clean.agents.ids:
        np.testing.assert_allclose(run.states(agent), reference.states[agent], rtol=0, atol=1e-9)
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["rejected_messages"] == {} and doc["handovers"] == []


def test_an_insider_with_f2s_certificate_cannot_fly_the_others(
    spawn, unhurried: Path, tmp_path: Path
) -> None:
    """Holding f2's certificate it puts control/f1, plan/leader, measurement/f1, truth/f1
    and the end event, and declares leader/f1 and leader/f2 while the mission flies: access
    control drops the puts and leader/f1 at every receiver, the settled agents ignore
    f2's claim to lead without a vacancy, and the flight equals a clean run to 1e-9.
    (It starts once the agents have settled: a claim made before any agent has started is
    the gap leadership terms close, docs/security.md.)"""
    report = tmp_path / "insider.json"
    procs: list[subprocess.Popen] = []
    pki = pki_dir()

    def attack(mission, port: int, run: str) -> None:
        creds = ["--ca", str(pki / "ca.pem"), "--cert", str(pki / "f2.pem"), "--key", str(pki / "f2.key")]
        cmd = [sys.executable, *ATTACKER, f"tls/127.0.0.1:{port}", run, "8", str(report), *creds]
        _start_under_attack(port, run, then=lambda: procs.append(subprocess.Popen(cmd)))

    run = _fly_attacked(spawn, unhurried, attack, procs)
    assert "ignoring f2's claim to lead" in run.log("f1")
    outcome = json.loads(report.read_text())
    assert outcome["sent"] > 1000 and outcome["received"] > 0, outcome  # in the mesh, sent what f2 may read
    _assert_clean(run, unhurried)


def test_a_recording_of_another_flight_replayed_by_an_insider_is_rejected_and_counted(
    spawn, unhurried: Path
) -> None:
    """f2's genuine plans of one flight, put back on this flight's plan/f2 key with f2's own
    certificate (access control lets them through): they carry the other flight's nonce, so
    every receiver rejects them as wrong_run, and the flight equals a clean run to 1e-9."""
    captured: list[bytes] = []

    def capture(mission, port: int, run: str) -> None:
        enough = threading.Event()

        def keep(sample) -> None:
            captured.append(sample.payload.to_bytes())
            if len(captured) >= 30:
                enough.set()

        with observer(port, run) as (session, ready):
            sub = session.declare_subscriber(f"formation/{run}/plan/f2", keep)
            ready()
            assert enough.wait(60)
            sub.undeclare()

    spawn("peer", OVERRIDES, during=capture, scenario_file=unhurried)

    def replay(mission, port: int, run: str) -> None:
        def put_recording() -> None:
            tls = Credentials.of("f2", pki_dir())
            bus = BusConfig(mode="peer", connect=(endpoint("127.0.0.1", port),), run=run, tls=tls)
            with open_session(bus) as session:
                for payload in captured * 3:
                    session.put(f"formation/{run}/plan/f2", payload)
                    time.sleep(0.002)

        _start_under_attack(port, run, then=put_recording)

    run = spawn("peer", OVERRIDES, during=replay, scenario_file=unhurried)
    assert all(code == 0 for code in run.codes.values()), run.codes
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["rejected_messages"].get("plan:wrong_run", 0) >= len(captured), doc["rejected_messages"]
    clean = scn.load(unhurried, overrides={"noise.kind": "both", "seed": 3, "time.duration_s": 8.0})
    reference = run_closed_loop(clean)
    for agent in clean.agents.ids:
        np.testing.assert_allclose(run.states(agent), reference.states[agent], rtol=0, atol=1e-9)


def test_the_card_commands_without_a_certificate_fail_at_once_with_one_line(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "agents.run", "--id", "leader", "--pki", str(tmp_path / "none")]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and "no certificate for 'leader'" in lines[0], out.stderr
    assert "formation pki" in lines[0] and "--insecure" in lines[0]


def test_pki_keys_are_private_and_certificates_name_their_identity(tmp_path: Path) -> None:
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    pki = str(tmp_path / "pki")
    cmd = [sys.executable, "-m", "mission.cli", "pki", "--out", pki, "--agents", "4", "--formation", "wedge"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    files = {p.name: p for p in (tmp_path / "pki").iterdir()}
    for ident in ("plant", "logger", "router", "observer", "leader", "f1", "f2", "f3"):
        assert files[f"{ident}.key"].stat().st_mode & 0o777 == 0o600, ident
        cert = x509.load_pem_x509_certificate(files[f"{ident}.pem"].read_bytes())
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == ident
    assert files["ca.key"].stat().st_mode & 0o777 == 0o600
    assert "BEGIN" not in out.stdout + out.stderr  # keys are never printed
