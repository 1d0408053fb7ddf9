"""A client written from docs/protocol.md alone: zenoh, msgpack and numpy, none of our code.

It connects as the observer (the Zenoh settings of "Connecting"), asks for the scenario,
decodes every message of a flight by the tables of "Keys and messages", tells who led at
each step from the plans, and scores the flight by "Metrics document" from the truth and
the scenario map: every RMSE and separation must equal the logger's metrics.json.
"""

from __future__ import annotations

import itertools
import json
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from runtime.pki import pki_dir  # where the test deployment's certificates are, nothing more

pytestmark = pytest.mark.integration

FIELDS = {  # kind -> (required, optional), as the table lists them
    "measurement": ({"agent", "step", "t_s", "observed", "values", "deadline_s", "held_s"}, {"relative"}),
    "estimate": ({"agent", "step", "t_s", "state", "covariance_diag", "innovation"}, {"suspects", "sent"}),
    "truth": ({"agent", "step", "t_s", "state", "control", "failsafe"}, set()),
    "control": ({"agent", "step", "u", "solve_s", "iterations", "success"}, {"ahead_rows", "ahead"}),
    "plan": ({"agent", "step", "rows", "states", "prior"}, {"position_sigma_m", "follows"}),
    "event": ({"event", "step", "detail"}, set()),
}
HEADER = {"v", "kind", "run"}
SIZES = {"planar": (6, 2, [0, 2]), "spatial": (12, 4, [0, 1, 2])}
"""vehicle.kind -> (nx, nu, the position's indices), as "Conventions" lists them."""
HELIX = Path(__file__).resolve().parents[2] / "scenarios" / "helix.toml"


def f64(raw: bytes, *shape: int) -> np.ndarray:
    return np.frombuffer(raw, dtype="<f8").reshape(shape)


def connect(port: int) -> zenoh.Session:
    """The observer's session, by the page's list of settings."""
    me = pki_dir() / "observer"
    conf = zenoh.Config()
    for key, value in {
        "mode": "peer",
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": True,
        "scouting/gossip/multihop": True,
        "connect/endpoints": [f"tls/127.0.0.1:{port}"],
        "listen/endpoints": ["tls/127.0.0.1:0"],
        "transport/link/tls": {
            "root_ca_certificate": str(me / "ca.pem"),
            "listen_certificate": str(me / "observer.pem"),
            "connect_certificate": str(me / "observer.pem"),
            "listen_private_key": str(me / "observer.key"),
            "connect_private_key": str(me / "observer.key"),
            "enable_mtls": True,
            "verify_name_on_connect": True,
        },
    }.items():
        conf.insert_json5(key, json.dumps(value))
    return zenoh.open(conf)


class Listener:
    """Every sample of the run, raw, until the metrics document comes."""

    def __init__(self) -> None:
        self.samples: list[tuple[str, dict]] = []
        self.done = threading.Event()
        self.lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        raw = msgpack.unpackb(sample.payload.to_bytes())
        with self.lock:
            self.samples.append((str(sample.key_expr), raw))
        if raw.get("kind") == "metrics":
            self.done.set()


def record(listener: Listener):
    def during(mission, port: int, run: str) -> None:
        with connect(port) as session:
            subscriber = session.declare_subscriber(f"formation/{run}/**", listener)
            replies = list(session.get(f"formation/{run}/scenario", timeout=10.0))
            assert len(replies) == 1 and str(replies[0].ok.key_expr) == f"formation/{run}/scenario"
            listener.samples.append(("scenario", msgpack.unpackb(replies[0].ok.payload.to_bytes())))
            # held while we listen: a token dropped is a token undeclared
            token = session.liveliness().declare_token(f"formation/{run}/alive/observer")
            assert listener.done.wait(120), "no metrics document"
            token.undeclare()
            subscriber.undeclare()
            time.sleep(0.2)

    return during


def slots_and_edges(sc: dict, leader: str) -> tuple[dict, list[tuple[str, str, float]]]:
    """The triangle or the tetrahedron of "Slots and the distance graph" (every pair an edge)."""
    f, ids = sc["formation"], sc["agents"]["ids"]
    followers = [a for a in ids if a != leader]
    if f["kind"] == "triangle":
        d_lf, half = f["d_leader_follower_m"], f["d_follower_follower_m"] / 2
        h = np.sqrt(d_lf**2 - half**2)
        slots = {leader: (0.0, 0.0), followers[0]: (-h, half), followers[1]: (-h, -half)}
    else:
        assert f["kind"] == "tetrahedron"
        e = f["spacing_m"]
        a = np.deg2rad([90.0, 210.0, 330.0])
        corners = [(-e * np.sqrt(2 / 3), e / np.sqrt(3) * np.cos(x), e / np.sqrt(3) * np.sin(x)) for x in a]
        slots = {leader: (0.0, 0.0, 0.0), **dict(zip(followers, corners, strict=True))}
    edges = [
        (a, b, float(np.linalg.norm(np.subtract(slots[a], slots[b]))))
        for a, b in itertools.combinations(slots, 2)
    ]
    return slots, edges


def reference(sc: dict, t: np.ndarray) -> np.ndarray:
    """Gamma_r at ``t`` by the scenario map's ``reference.kind``."""
    r = sc["reference"]
    if r["kind"] == "sine":
        return np.stack(
            [
                r["y_start_m"] + r["y_speed_m_s"] * t,
                r["z_offset_m"] + r["z_amplitude_m"] * np.sin(r["z_omega_rad_s"] * t),
            ],
            1,
        )
    assert r["kind"] == "helix"
    (cx, cy), big_r, w = r["centre_m"], r["radius_m"], r["omega_rad_s"]
    return np.stack(
        [cx + big_r * np.cos(w * t), cy + big_r * np.sin(w * t), r["z_start_m"] + r["climb_m_s"] * t], 1
    )


def decode(samples: list, nonce: str, ids: list, steps: int, n: int, sizes: tuple) -> tuple:
    """Every sample checked against its table: (truth rows per agent, the claims the solved
    plans of each step follow, the kinds seen, the metrics document)."""
    nx, nu, position = sizes
    truth = {a: np.full((steps + 1, nx), np.nan) for a in ids}
    follows: dict[int, set] = {}
    kinds = set()
    metrics = None
    for key, raw in samples:
        kind = raw.get("kind")
        if key.endswith("/scenario"):
            continue
        assert raw["v"] == 4 and raw["run"] == nonce, (key, raw)
        if kind == "metrics":
            metrics = raw["body"]
            continue
        if "/alive/" in key or "/leader/" in key or "/vote/" in key:
            continue
        required, optional = FIELDS[kind]
        assert required <= set(raw) - HEADER <= required | optional, (kind, set(raw))
        assert key.split("/")[2] == kind and (kind == "event" or key.split("/")[3] == raw["agent"])
        kinds.add(kind)
        if kind == "truth":
            assert raw["step"] >= 1
            truth[raw["agent"]][raw["step"]] = f64(raw["state"], nx)
            f64(raw["control"], nu)
        elif kind == "plan":
            f64(raw["states"], raw["rows"], nx)  # N + 1 rows of nx
            assert raw["rows"] == n + 1
            if not raw["prior"]:
                follows.setdefault(raw["step"], set()).add(tuple(raw["follows"]))
        elif kind == "measurement":
            assert f64(raw["values"], len(raw["observed"])).size == len(raw["observed"])
            assert all(0 <= i < nx for i in raw["observed"])
            dim = len(position)  # range then one angle in the plane, two in space
            assert all(f64(r, dim)[0] >= 0 for r in raw.get("relative", {}).values())
        elif kind == "control":
            f64(raw["u"], nu)
            f64(raw.get("ahead", b""), raw.get("ahead_rows", 0), nu)
    return truth, follows, kinds, metrics


@pytest.mark.parametrize(
    ("scenario_file", "extra"),
    [(None, ()), (HELIX, ("--duration", "4", "--leader-method", "daqp", "--follower-method", "gn"))],
    ids=["plane", "space"],
)
def test_a_client_from_the_page_alone_decodes_every_message_and_scores_the_flight(
    spawn, scenario_file: Path | None, extra: tuple
) -> None:
    listener = Listener()
    flags = ("--noise", "localisation", "--seed", "3", *extra)
    run = spawn("peer", flags, during=record(listener), scenario_file=scenario_file)
    assert all(code == 0 for code in run.codes.values()), run.codes
    (_, reply), *samples = listener.samples
    nonce, sc = reply["body"]["run_nonce"], reply["body"]["scenario"]
    assert reply["v"] == 4 and reply["kind"] == "scenario" and reply["run"] == nonce
    nx, nu, position = SIZES[sc["vehicle"]["kind"]]
    ids, dt, n = sc["agents"]["ids"], sc["time"]["dt_s"], round(sc["time"]["horizon_s"] / sc["time"]["dt_s"])
    steps = round(sc["time"]["duration_s"] / dt)
    truth, follows, kinds, metrics = decode(samples, nonce, ids, steps, n, (nx, nu, position))
    assert kinds == set(FIELDS) and metrics is not None
    # who led: every solved plan of every step follows the same claim, the leader's of term 0
    assert {c for s in follows.values() for c in s} == {(0, sc["agents"]["leader"])}
    # the score, by the page's formulas, on truth rows 1..K
    leader = sc["agents"]["leader"]
    ref = reference(sc, np.arange(1, steps + 1) * dt)
    pos = {a: truth[a][1:, position] for a in ids}
    assert not any(np.isnan(p).any() for p in pos.values())
    tracking = np.sqrt(np.mean(np.sum((pos[leader] - ref) ** 2, axis=1)))
    assert tracking == pytest.approx(metrics["tracking_rmse_m"], rel=1e-9)
    _, edges = slots_and_edges(sc, leader)
    err2 = {f"{a}-{b}": (np.linalg.norm(pos[a] - pos[b], axis=1) - d) ** 2 for a, b, d in edges}
    for name, e2 in err2.items():
        assert np.sqrt(e2.mean()) == pytest.approx(metrics["pair_distance_rmse_m"][name], rel=1e-9)
    for f in (a for a in ids if a != leader):
        mine = np.concatenate([e2 for name, e2 in err2.items() if f in name.split("-")])
        assert np.sqrt(mine.mean()) == pytest.approx(metrics["formation_rmse_m"][f], rel=1e-9)
    for a, b in itertools.combinations(ids, 2):
        least = np.linalg.norm(pos[a] - pos[b], axis=1).min()
        assert least == pytest.approx(metrics["pair_min_separation_m"][f"{a}-{b}"], rel=1e-9)
    assert min(metrics["pair_min_separation_m"].values()) == metrics["min_separation_m"]
    assert metrics == json.loads(Path(run.run_dir / "metrics.json").read_text()) | {"run": metrics["run"]}
