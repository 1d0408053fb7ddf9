"""`docker compose up --exit-code-from logger` stops every service once the logger exits:
the README's command is race-free only if nothing of the run is still to come by then."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import pytest

from common import scenario as scn
from mission.launcher import Mission, free_port, mission_commands
from runtime.pki import pki_dir

pytestmark = [pytest.mark.integration]

DURATION_S = 3.0
STEPS = 60


def test_stopping_every_service_when_the_logger_exits_loses_nothing(tmp_path: Path) -> None:
    """The compose topology (every process a client of a router) on 127.0.0.1.  The moment
    the logger has exited, every other process gets SIGTERM, as Compose does: the record is
    whole (every step scored, no message lost), the plant had flown every step, and each
    process stops cleanly (exit 0) from where it was, waiting for the logger to leave."""
    port = free_port()
    run = f"compose-end-{port}"
    specs = mission_commands(
        scn.load().agents.ids,
        scenario_args=("--scenario", str(scn.DEFAULT_SCENARIO), "--duration", str(DURATION_S)),
        topology="router",
        port=port,
        run=run,
        out=str(tmp_path),
        pki=str(pki_dir()),
    )
    with Mission(specs, tmp_path / run / "logs", port) as mission:
        logger = mission.procs["logger"]
        deadline = time.monotonic() + 120
        while logger.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert logger.returncode == 0, logger.returncode
        others = {n: p for n, p in mission.procs.items() if n != "logger"}
        for p in others.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        codes = {n: p.wait(timeout=10) for n, p in others.items()}  # Compose's grace, then SIGKILL
    assert codes == dict.fromkeys(others, 0), codes
    doc = json.loads((tmp_path / run / "metrics.json").read_text())
    assert doc["steps_completed"] == doc["steps_scored"] == STEPS, doc
    assert doc["lost_messages"] == {} and set(doc["missing_truth"].values()) == {0}, doc
    plant_log = (tmp_path / run / "logs" / "plant.log").read_text()
    assert f"end after {STEPS} steps" in plant_log, plant_log[-500:]
