"""Only who may, may: the mission over mutual TLS against a program with no certificate."""

from __future__ import annotations

import datetime as dt
import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common import scenario as scn
from mission.closed_loop import run_closed_loop
from runtime.bus import BusConfig, endpoint, open_session
from runtime.pki import Credentials, pki_dir, session_id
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
        extra = [] if how == "tcp" else ["--ca", str(pki_dir() / "ca" / "ca.pem")]
        cmd = [sys.executable, *ATTACKER, f"{proto}/127.0.0.1:{port}", run, "8", str(report), *extra]
        procs.append(subprocess.Popen(cmd))
        _start_under_attack(port, run)

    run = _fly_attacked(spawn, unhurried, attack, procs)
    outcome = json.loads(report.read_text())
    assert outcome["sent"] > 1000, outcome  # it really tried
    assert outcome["received"] == 0 and outcome["peers"] == 0, outcome
    _assert_clean(run, unhurried)


OVERRIDES = ("--noise", "both", "--seed", "3", "--duration", "8")


def _start_under_attack(port: int, run: str, then=None, insecure: bool = False) -> None:
    """Start the mission (the plant waits for the observer) and, once it flies, ``then()``."""
    started = threading.Event()
    with observer(port, run, insecure) as (session, ready):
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


def _beside_attacker(
    spawn,
    flags: list[str],
    seconds: float,
    report: Path,
    *spawn_args,
    head_start_s: float = 0.0,
    **spawn_kwargs,
):
    """Fly a mission with the attacker program (``flags``, for ``seconds``) started
    ``head_start_s`` before the first step; the attacker is killed whatever happens."""
    procs: list[subprocess.Popen] = []

    def attack(mission, port: int, run: str) -> None:
        cmd = [sys.executable, *ATTACKER, f"tls/127.0.0.1:{port}", run, str(seconds), str(report), *flags]
        procs.append(subprocess.Popen(cmd))
        time.sleep(head_start_s)
        _start_under_attack(port, run)

    try:
        run = spawn(*spawn_args, during=attack, **spawn_kwargs)
        procs[0].wait(60)
    finally:
        for p in procs:
            p.kill()
            p.wait()
    return run


def _copy_of_f2(zid: str) -> list[str]:
    """The attacker's flags to present f2's certificate (copied) under session id ``zid``."""
    own = pki_dir() / "f2"  # f2's own directory, stolen
    creds = ["--ca", str(own / "ca.pem"), "--cert", str(own / "f2.pem"), "--key", str(own / "f2.key")]
    bound = session_id(own / "f2.pem")
    return [*creds, "--zid", bound if zid == "bound" else "a77ac4e5"]


@pytest.mark.parametrize("zid", ["random", "bound"])
def test_a_copied_certificate_cannot_speak_beside_the_process_it_was_issued_to(
    spawn, unhurried: Path, tmp_path: Path, zid: str
) -> None:
    """A program with f2's certificate and key puts control/f1, plan/leader, measurement/f1,
    truth/f1 and the end event, and declares leader/f1 and leader/f2, while f2 flies.
    Under another session id access control admits none of it (f2's certificate speaks only
    from f2's bound id) and sends it nothing; under f2's own id it gets no link (the id is
    in the mesh already).  The flight equals a clean run to 1e-9."""
    report = tmp_path / "insider.json"
    procs: list[subprocess.Popen] = []

    def attack(mission, port: int, run: str) -> None:
        cmd = [sys.executable, *ATTACKER, f"tls/127.0.0.1:{port}", run, "8", str(report), *_copy_of_f2(zid)]
        _start_under_attack(port, run, then=lambda: procs.append(subprocess.Popen(cmd)))

    run = _fly_attacked(spawn, unhurried, attack, procs)
    outcome = json.loads(report.read_text())
    assert outcome["sent"] > 1000 and outcome["received"] == 0, outcome
    if zid == "bound":
        assert outcome["peers"] == 0, outcome
    _assert_clean(run, unhurried)


def test_f2_claiming_the_lead_without_a_vacancy_is_ignored(spawn, unhurried: Path, tmp_path: Path) -> None:
    """A compromised f2 (here: the attacker program in f2's place, with its certificate and
    session id) declares leader/f2 for 3,000 terms, and one term "²" that is no number, while
    the leader is alive: the settled agents and the logger ignore every claim, the leader
    leads to the end (no handover), and the flood makes a handful of log lines, not
    thousands.  Its puts of control/f1, plan/leader, measurement/f1, truth/f1 and the end
    event, and its leader/f1 token, are denied by access control: none reaches a receiver
    (they carry no nonce, so any that did would be counted as wrong_run)."""
    report = tmp_path / "f2.json"
    # alive as f2 from the start (the plant waits for every agent), leading 2 s later
    as_f2 = [*_copy_of_f2("bound"), "--lead-after", "2", "--claims", "3000"]
    run = _beside_attacker(
        spawn, as_f2, 6, report, "peer", OVERRIDES, scenario_file=unhurried, without=("f2",)
    )
    assert json.loads(report.read_text())["peers"] > 0  # it was in the mesh, as f2
    assert "ignoring f2's claim to lead" in run.log("f1")
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["handovers"] == [] and doc["leader"] == "leader", doc
    assert doc["ignored_leader_claims"] == 3000, doc["ignored_leader_claims"]
    assert doc["rejected_messages"] == {"leader:malformed_key": 1}, doc["rejected_messages"]
    assert doc["plant_rejected_messages"] == {}, doc
    for name in ("leader", "f1", "logger"):
        warnings = [line for line in run.log(name).splitlines() if "WARNING" in line]
        assert len(warnings) < 20, (name, len(warnings), warnings[:5])


@pytest.mark.parametrize(("agent", "claim"), [("f1", "2:1"), ("f1", "1.5:999999999"), ("f2", "2:1")])
def test_a_compromised_agent_claiming_the_lead_while_the_leader_lives_changes_nothing(
    spawn, unhurried: Path, agent: str, claim: str
) -> None:
    """Its own process, with its own certificate, declares leader/<itself>/<term> and its
    own vacancy vote while the leader flies on (f1 is the leader's successor): one vote is
    no quorum, so nobody takes the claim, the leader leads to the end and the flight equals
    a clean single-process run to 1e-9; the claim is ignored, counted and logged once."""
    run = spawn("peer", OVERRIDES, scenario_file=unhurried, extra_args={agent: ("--claim-lead", claim)})
    assert all(code == 0 for code in run.codes.values()), run.codes
    _assert_clean(run, unhurried)
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["leader"] == "leader" and doc["ignored_leader_claims"] == 1, doc
    others = [a for a in ("leader", "f1", "f2") if a != agent]
    for other in others:
        assert f"ignoring {agent}'s claim to lead" in run.log(other), other
        assert "leads the formation (term" not in run.log(other)
    assert "withdrawing my claim" not in run.log("leader")


def _forged_claim_visible(port: int, run: str) -> None:
    """The gate of the next test: the rest start once f2's forged claim is in the mesh."""
    with observer(port, run) as (session, _ready):
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if list(session.liveliness().get(f"formation/{run}/leader/f2/*", timeout=1.0)):
                return
            time.sleep(0.1)
    raise AssertionError("f2 never declared its claim")


def test_a_claim_forged_before_any_other_agent_starts_is_taken_by_nobody(spawn, unhurried: Path) -> None:
    """f2 starts first and claims term 1 (with its own vote for term 0) before the leader
    and f1 exist: joining, each takes only an admissible claim, so the leader claims term 0
    as if f2's were not there, and the flight equals a clean run to 1e-9."""
    run = spawn(
        "peer",
        OVERRIDES,
        scenario_file=unhurried,
        extra_args={"f2": ("--claim-lead", "start:1")},
        first=("f2", _forged_claim_visible),
    )
    assert all(code == 0 for code in run.codes.values()), run.codes
    _assert_clean(run, unhurried)
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["leader"] == "leader" and doc["ignored_leader_claims"] == 1, doc
    assert "leading the formation (term 0)" in run.log("leader")
    assert "f2 leads" not in run.log("f1") and "f2 leads" not in run.log("leader")


def test_a_recording_of_another_flight_replayed_into_this_one_is_rejected_and_counted(
    spawn, unhurried: Path
) -> None:
    """f2's genuine plans of one flight, put back on this flight's plan/f2 key: they carry
    the other flight's nonce, so every receiver rejects them as wrong_run, and the flight
    equals a clean run to 1e-9.  Over plain TCP (``--insecure``), where nothing else stops
    them: the nonce is checked whatever the transport (with TLS only f2's own process could
    put them, see the test above)."""
    captured: list[bytes] = []

    def capture(mission, port: int, run: str) -> None:
        enough = threading.Event()

        def keep(sample) -> None:
            captured.append(sample.payload.to_bytes())
            if len(captured) >= 30:
                enough.set()

        with observer(port, run, insecure=True) as (session, ready):
            sub = session.declare_subscriber(f"formation/{run}/plan/f2", keep)
            ready()
            assert enough.wait(60)
            sub.undeclare()

    spawn("peer", OVERRIDES, during=capture, scenario_file=unhurried, insecure=True)

    def replay(mission, port: int, run: str) -> None:
        def put_recording() -> None:
            bus = BusConfig(mode="peer", connect=(endpoint("127.0.0.1", port, secure=False),), run=run)
            with open_session(bus) as session:
                for payload in captured * 3:
                    session.put(f"formation/{run}/plan/f2", payload)
                    time.sleep(0.002)

        _start_under_attack(port, run, then=put_recording, insecure=True)

    run = spawn("peer", OVERRIDES, during=replay, scenario_file=unhurried, insecure=True)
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


def test_pki_gives_each_identity_its_own_directory_and_keeps_the_ca_key_apart(tmp_path: Path) -> None:
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    pki = tmp_path / "pki"
    cmd = [sys.executable, "-m", "mission.cli", "pki", "--out", str(pki), "--agents", "4"]
    cmd += ["--formation", "wedge"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    for ident in ("plant", "logger", "router", "observer", "leader", "f1", "f2", "f3"):
        here = pki / ident
        assert sorted(p.name for p in here.glob("*.key")) == [f"{ident}.key"], ident  # its own, no other
        assert (here / f"{ident}.key").stat().st_mode & 0o777 == 0o600, ident
        cert = x509.load_pem_x509_certificate((here / f"{ident}.pem").read_bytes())
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == ident
    assert (pki / "ca" / "ca.key").stat().st_mode & 0o777 == 0o600
    assert "BEGIN" not in out.stdout + out.stderr  # keys are never printed


def _spoiled(tmp_path: Path, how: str) -> Path:
    """A copy of f1's directory made untrustworthy in one way."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.x509.oid import NameOID

    here = tmp_path / "f1"
    shutil.copytree(pki_dir() / "f1", here)
    os.chmod(here, 0o700)
    if how == "0644-key":
        os.chmod(here / "f1.key", 0o644)
    elif how == "mismatched-key":
        shutil.copy(pki_dir() / "f2" / "f2.key", here / "f1.key")
        os.chmod(here / "f1.key", 0o600)
    else:
        ca_key = serialization.load_pem_private_key((pki_dir() / "ca" / "ca.key").read_bytes(), None)
        key = serialization.load_pem_private_key((here / "f1.key").read_bytes(), None)
        now = dt.datetime.now(dt.UTC)
        days = -1 if how == "expired" else 30
        name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "f2" if how == "wrong-cn" else "f1")])
        cert = (
            x509.CertificateBuilder()
            .subject_name(name)
            .issuer_name(x509.load_pem_x509_certificate((here / "ca.pem").read_bytes()).subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(days=3))
            .not_valid_after(now + dt.timedelta(days=days))
            .sign(ca_key, hashes.SHA256())
        )
        (here / "f1.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return here


@pytest.mark.parametrize(
    ("how", "needle"),
    [
        ("expired", "f1.pem: the certificate expired on"),
        ("wrong-cn", "f1.pem: the certificate is 'f2''s, not 'f1''s"),
        ("mismatched-key", "f1.key: not the key of"),
        ("0644-key", "f1.key: readable by others (mode 0644): chmod 600"),
    ],
)
def test_a_process_with_bad_credentials_of_ours_stops_with_one_line_naming_the_file(
    tmp_path: Path, how: str, needle: str
) -> None:
    """Before any session: the card's command, its own directory spoiled one way, exits 2
    with one line that names the file and the fix (not 60 s of silence)."""
    cmd = [sys.executable, "-m", "agents.run", "--id", "f1", "--pki", str(_spoiled(tmp_path, how))]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and needle in lines[0], out.stderr


def test_a_flood_from_a_copied_certificate_is_dropped_before_our_code_in_a_realtime_flight(
    spawn, tmp_path: Path
) -> None:
    """f2's copied certificate, under another session id, floods plan/f2 as fast as one
    Python thread can for the whole real-time flight: access control drops every put in
    Zenoh, before our code (they are well-formed plans under a guessed nonce: the logger,
    which reads every plan, would count any that reached it as wrong_run), and the flight
    completes every tick.  Only functional claims, which hold whatever the load: what the
    flood costs the real-time flight in fail-safe ticks, against a clean flight beside a
    busy core, is measured by ``python -m bench.flood --realtime --fast`` (docs/security.md)."""
    report = tmp_path / "flood.json"
    flood = [*_copy_of_f2("random"), "--flood", "f2"]
    run = _beside_attacker(
        spawn,
        flood,
        9,
        report,
        "peer",
        ("--duration", "5", "--leader-method", "daqp", "--follower-method", "gn"),
        head_start_s=3.0,  # flooding before step 0
        extra_args={"plant": ("--realtime",)},
        timeout_s=90,
    )
    assert all(code == 0 for code in run.codes.values()), run.codes
    outcome = json.loads(report.read_text())
    assert outcome["sent"] > 100_000 and not outcome["nonce_known"], outcome
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["steps"] == scn.load(overrides={"time.duration_s": 5.0}).time.steps
    assert doc["steps_scored"] == doc["steps_completed"] == doc["steps"], doc
    assert doc["rejected_messages"] == {}, doc  # the logger reads every plan: none of the flood's
    assert doc["failsafe_steps"] == doc["deadline_misses"], doc
    # the plant hears only controls, which the flood never puts: all it may reject is our own
    # agents' controls that came after their tick, one per tick flown on the fail-safe;
    # anything else would be the flood reaching our code
    plant_rejected = dict(doc["plant_rejected_messages"])
    late = plant_rejected.pop("control:stale_step", 0)
    assert plant_rejected == {} and late <= sum(doc["failsafe_steps"].values()), doc


def test_a_session_holding_f2s_id_under_another_certificate_is_named_by_the_plant(
    spawn, tmp_path: Path
) -> None:
    """The observer's certificate (which may put nothing) opened under f2's bound session id
    before f2 starts: Zenoh admits one session per id and does not tie an id to a
    certificate, so f2 cannot join.  What the deployment can do is say so: the plant reads
    each link's certificate name (Zenoh's link info) and names the holder at once, and its
    start timeout says why f2 never joined, instead of a bare "never joined"."""
    from runtime.bus import BusConfig, endpoint

    quick = tmp_path / "quick-start.toml"
    quick.write_text(
        scn.DEFAULT_SCENARIO.read_text().replace("start_timeout_s = 60.0", "start_timeout_s = 10.0")
    )
    held: list = []

    def squat(port: int, run: str) -> None:
        observer_creds = Credentials.of("observer", pki_dir())
        bus = BusConfig(
            mode="peer", connect=(endpoint("127.0.0.1", port, True),), run=run, tls=observer_creds
        )
        conf = bus.zenoh_config()
        conf.insert_json5("id", json.dumps(session_id(pki_dir() / "f2" / "f2.pem")))
        held.append(zenoh.open(conf))
        time.sleep(1.0)  # linked to the plant before f2 starts

    try:
        run = spawn("peer", (), scenario_file=quick, first=("logger", squat), timeout_s=60)
    finally:
        for session in held:
            session.close()
    assert run.codes["plant"] == 2, run.codes
    line = "f2's session id is held by a session with the certificate of 'observer'"
    assert line in run.log("plant") and "start timeout: f2 never joined (" in run.log("plant"), run.log(
        "plant"
    )


def test_a_query_flood_is_limited_per_source_in_zenoh_and_changes_nothing(
    spawn, unhurried: Path, tmp_path: Path
) -> None:
    """Two sessions allowed to ask, each asking 1,000 times a second through the flight: a
    viewer (the observer's certificate) asks the plant's ``scenario``, a compromised agent
    (f3's certificate and bound id: in the deployment, not flying) asks the leader's
    ``plans/leader``.  Zenoh's ingress limit (runtime/query_limits.py) lets through at most
    one query per source per interval, so the plant answers the viewer at most 10 times a
    second and the leader hears at most 20 of f3's queries a second (beside its neighbours'
    own, which come on their own links); the flight equals a clean run to 1e-9."""
    from runtime.query_limits import PLAN_QUERIES_HZ, SCENARIO_QUERIES_HZ

    reports = {who: tmp_path / f"{who}.json" for who in ("observer", "f3")}
    procs: list[subprocess.Popen] = []

    def creds(who: str) -> list[str]:
        own = pki_dir() / who
        flags = ["--ca", str(own / "ca.pem"), "--cert", str(own / f"{who}.pem")]
        flags += ["--key", str(own / f"{who}.key")]
        return flags + (["--zid", session_id(own / f"{who}.pem")] if who != "observer" else [])

    def attack(mission, port: int, run: str) -> None:
        asks = {"observer": "scenario", "f3": "plans/leader?step=1"}
        for who, report in reports.items():
            cmd = [sys.executable, *ATTACKER, f"tls/127.0.0.1:{port}", run, "5", str(report)]
            procs.append(subprocess.Popen([*cmd, *creds(who), "--ask", asks[who], "--rate", "1000"]))
        _start_under_attack(port, run)

    try:
        run = spawn("peer", OVERRIDES, during=attack, scenario_file=unhurried)
        for p in procs:
            p.wait(60)
    finally:
        for p in procs:
            p.kill()
            p.wait()
    assert all(code == 0 for code in run.codes.values()), run.codes
    viewer, agent = (json.loads(reports[who].read_text()) for who in ("observer", "f3"))
    for outcome in (viewer, agent):
        assert outcome["session"] and outcome["asked"] > 1000, outcome
    # at most one per interval, the first of the run's intervals included
    assert 0 < viewer["answered"] <= SCENARIO_QUERIES_HZ * viewer["ask_s"] + 1, viewer
    heard = int(re.search(r"(\d+) queries of our plans heard", run.log("leader")).group(1))
    genuine = sum(int(re.search(r"(\d+) plans asked for again", run.log(f)).group(1)) for f in ("f1", "f2"))
    assert 0 < heard <= PLAN_QUERIES_HZ * agent["ask_s"] + 1 + genuine, (heard, genuine, agent)
    _assert_clean(run, unhurried)
