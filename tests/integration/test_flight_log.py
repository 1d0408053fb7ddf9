"""The flight log, read by an independent reader, and the report made from it alone."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from PIL import Image

from common import scenario as scn
from mission.report import make_report
from recorder.flight_log import read_log
from recorder.metrics import score_scenario
from tests.integration.conftest import kill_at_step

pytestmark = pytest.mark.integration

PNGS = (
    "leader_states.png",
    "leader_controls.png",
    "tracking_error.png",
    "trajectories.png",
    "formation_snapshots.png",
    "distance_errors.png",
    "separation.png",
    "solve_times.png",
    "estimates.png",
)


@pytest.fixture(scope="module")
def flown(tmp_path_factory) -> Path:
    """One short noisy mission (3 s), shared by the tests of this module."""
    from mission.launcher import Mission, free_port, mission_commands

    out = tmp_path_factory.mktemp("flight")
    port = free_port()
    specs = mission_commands(
        scn.load().agents.ids,
        scenario_args=("--scenario", str(scn.DEFAULT_SCENARIO), "--noise", "both", "--duration", "3"),
        port=port,
        run="fl",
        out=str(out),
    )
    with Mission(specs, out / "fl" / "logs", port) as m:
        codes = m.wait(120)
    assert all(c == 0 for c in codes.values()), codes
    return out / "fl"


def test_independent_reader_reads_every_message(flown: Path) -> None:
    with open(flown / "flight.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = [channel.topic for _s, channel, _m in reader.iter_messages()]
    assert summary is not None and summary.statistics.message_count == len(topics)
    steps = 60
    agents = ("leader", "f1", "f2")
    assert sum(t.startswith("/truth/") for t in topics) == steps * len(agents)
    for agent in agents:
        assert topics.count(f"/control/{agent}") == steps
        assert topics.count(f"/measurement/{agent}") == steps
    assert topics.count("/events") == 2 and topics.count("/metrics") == 1


def test_truth_channel_reproduces_the_metrics(flown: Path) -> None:
    contents = read_log(flown / "flight.mcap")
    assert contents.complete
    scenario = scn.from_dict(json.loads(contents.metadata["scenario"]["toml_dict"]))
    truth: dict[str, dict[int, list[float]]] = {}
    for topic, _t, data in contents.messages:
        if topic.startswith("/truth/"):
            body = json.loads(data)
            truth.setdefault(body["agent"], {})[body["step"]] = list(body["state"].values())
    x0 = scenario.initial_states()
    states = {a: np.vstack([x0[a], [d[k] for k in sorted(d)]]) for a, d in truth.items()}
    doc = score_scenario(scenario, run="check", states=states, solve_s={})
    metrics = json.loads((flown / "metrics.json").read_text())
    assert abs(doc["tracking_rmse_m"] - metrics["tracking_rmse_m"]) < 1e-12
    for f, v in metrics["formation_rmse_m"].items():
        assert abs(doc["formation_rmse_m"][f] - v) < 1e-12


def test_report_from_the_log_alone(flown: Path, tmp_path: Path) -> None:
    result = make_report([flown], tmp_path)
    names = {p.name for p in result["files"]}
    assert names == {*PNGS, "formation.gif"}
    for name in PNGS:
        with Image.open(tmp_path / name) as im:
            assert im.format == "PNG" and im.width >= 600 and im.height >= 300
    with Image.open(tmp_path / "formation.gif") as gif:
        assert gif.format == "GIF" and gif.n_frames >= 20
    assert (tmp_path / "formation.gif").stat().st_size < 1_000_000
    metrics = json.loads((flown / "metrics.json").read_text())
    e = result["tracking_error_m"]
    assert abs(np.sqrt(np.mean(e * e)) - metrics["tracking_rmse_m"]) < 1e-12
    for name, err in result["distance_errors_m"].items():
        assert abs(np.sqrt(np.mean(err * err)) - metrics["pair_distance_rmse_m"][name]) < 1e-12
    assert set(result["separations_m"]) == set(metrics["pair_min_separation_m"])
    for name, dist in result["separations_m"].items():
        assert abs(np.min(dist) - metrics["pair_min_separation_m"][name]) < 1e-12


def test_the_log_holds_each_agents_estimate_and_honest_fixes(flown: Path) -> None:
    """Every agent logged its estimate at every step; the fixes' errors against the truth
    have the sensor's sigma (0.2 m), the estimate's are smaller and inside its 3 sigma."""
    from mission.report import estimation_errors, read_flight

    d = read_flight(flown)
    for agent in d.scenario.agents.ids:
        assert sorted(d.estimates[agent]) == list(range(60))
        assert set(d.readings[agent][5]) == {"y", "z", "phi", "dphi"}  # no velocities: not measured
        for steps, err, two_sigma, fix in estimation_errors(d, agent).values():
            assert len(steps) == 59  # truth from step 1 on
            assert 0.12 < np.std(fix) < 0.3
            assert np.sqrt(np.mean(err**2)) < 0.6 * np.std(fix)
            assert np.mean(np.abs(err) < 1.5 * two_sigma) > 0.9


def test_sigkilled_logger_leaves_a_readable_log(spawn) -> None:
    run = spawn("peer", ("--noise", "none"), at_steps=kill_at_step("logger", 80))
    assert run.codes["logger"] == -signal.SIGKILL
    contents = read_log(run.run_dir / "flight.mcap")
    assert not contents.complete  # no summary: the logger never finished
    truth_steps: dict[str, set[int]] = {}
    for topic, _t, data in contents.messages:
        if topic.startswith("/truth/"):
            body = json.loads(data)
            truth_steps.setdefault(body["agent"], set()).add(body["step"])
    # killed at step 80 with an fsync every simulated second (20 steps): 1..60 survive at least
    for agent in ("leader", "f1", "f2"):
        assert set(range(1, 61)) <= truth_steps[agent], agent
