"""The live view (recorder/live_view.py): a client speaking Foxglove's WebSocket protocol to a
live mission sees every agent's pose at every step as the flight log has it, and a
viewer, one that comes and goes, one that hangs, or none change no figure of the flight."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from common.model import PHI, POSITION
from mission.launcher import free_port
from recorder.viewer import Viewer, protobuf_class

pytestmark = [pytest.mark.integration]
FLIGHT = ("--duration", "3")  # the paper's noise: the bodies roll
SCORES = ("tracking_rmse_m", "formation_rmse_m", "pair_distance_rmse_m", "failsafe_steps", "steps_completed")


def _fly(tmp_path: Path, name: str, *viewers: Viewer) -> Path:
    """``formation up`` with the live view and ``viewers`` on its port, or without; the
    run's directory."""
    cmd = [sys.executable, "-m", "mission.cli", "up", "--quiet", "--out", str(tmp_path), "--run", name]
    cmd += FLIGHT
    if viewers:
        cmd += ["--live", "--live-port", str(viewers[0].port), "--live-wait-s", "60"]
    threads = [v.start() for v in viewers]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    for viewer, thread in zip(viewers, threads, strict=True):
        viewer.stop.set()
        thread.join(10)
    assert done.returncode == 0, done.stderr[-2000:]
    return tmp_path / name


def _same_flight(a: Path, b: Path) -> None:
    ma, mb = (json.loads((r / "metrics.json").read_text()) for r in (a, b))
    assert {k: ma[k] for k in SCORES} == {k: mb[k] for k in SCORES}
    with np.load(a / "trajectories.npz") as ta, np.load(b / "trajectories.npz") as tb:
        assert set(ta) == set(tb)
        for key in ta:
            assert np.array_equal(ta[key], tb[key]), key


def test_a_live_viewer_sees_every_pose_and_no_viewer_changes_the_flight(tmp_path: Path) -> None:
    watched = Viewer(free_port())
    live = _fly(tmp_path, "watched", watched)
    steps = json.loads((live / "metrics.json").read_text())["steps_completed"]
    with np.load(live / "trajectories.npz") as truth:
        states = {k.removeprefix("states_"): truth[k] for k in truth if k.startswith("states_")}

    # every agent's pose at every step, as the flight log's truth (to 1e-9)
    scenes = watched.received["/scene"]
    assert [t for t, _ in scenes] == [round(k * 0.05 * 1e9) for k in range(steps + 1)]
    for k, (_, scene) in enumerate(scenes):
        bodies = {
            e.id.removeprefix("quad/"): e.cubes[0].pose for e in scene.entities if e.id.startswith("quad/")
        }
        assert set(bodies) == set(states)
        for agent, pose in bodies.items():
            y, z = states[agent][k, list(POSITION)]
            assert (
                abs(pose.position.y - y) < 1e-9 and abs(pose.position.z - z) < 1e-9 and pose.position.x == 0
            )
            assert abs(pose.orientation.x - np.sin(states[agent][k, PHI] / 2)) < 1e-9
    tracking = watched.received["/plot/tracking"]
    assert len(tracking) == steps + 1 and all(np.isfinite(r["error_m"]) for _, r in tracking)
    assert {"/plot/pairs", "/plot/control/f1", "/plot/solve/leader", "/plot/estimate/f2"} <= set(
        watched.received
    )

    # the same scene in the file: it validates, and its scene decodes with the Foxglove schema
    with (live / "flight.mcap").open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        from_file = [
            (msg.log_time, protobuf_class(schema.name, schema.data).FromString(msg.data))
            for schema, _, msg in reader.iter_messages(topics=["/scene"])
        ]
    assert [(t, m.SerializeToString()) for t, m in from_file] == [
        (t, m.SerializeToString()) for t, m in scenes
    ]

    # one viewer that drops and comes back every 0.2 s, one that subscribed and hung
    port = free_port()
    flapping, stalled = Viewer(port, flap_s=0.2), Viewer(port, stall=True)
    _same_flight(live, _fly(tmp_path, "flapping", flapping, stalled))
    assert flapping.connections >= 2 and stalled.connections == 1
    _same_flight(live, _fly(tmp_path, "unwatched"))

    report = subprocess.run(
        [sys.executable, "-m", "mission.cli", "report", str(live)],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert report.returncode == 0, report.stderr[-2000:]
