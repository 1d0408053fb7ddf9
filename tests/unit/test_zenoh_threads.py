"""Zenoh's thread pools (runtime/zenoh_threads.py): set by the entry points, never by an import."""

from __future__ import annotations

import json
import os
import subprocess
import sys

PROBE = """
import json, os, sys
import time
import quad_formation, runtime.bus, agents.process
from mission.launcher import free_port
from runtime.bus import BusConfig, endpoint, open_session
from runtime.zenoh_threads import few_zenoh_threads

before = os.environ.get("ZENOH_RUNTIME")
if sys.argv[1] == "set":
    few_zenoh_threads()
port = free_port()
hub = BusConfig(listen=(endpoint("127.0.0.1", port, False),))
peer = BusConfig(connect=(endpoint("127.0.0.1", port, False),))
with open_session(hub) as a, open_session(peer):
    for _ in range(100):  # until the link is up (its reading threads start with it)
        if list(a.info.peers_zid()):
            break
        time.sleep(0.05)
    time.sleep(0.2)
    names = [open(f"/proc/self/task/{t}/comm").read().strip() for t in os.listdir("/proc/self/task")]
print(json.dumps({"before": before, "rx": sum(n.startswith("rx-") for n in names),
                  "tx": sum(n.startswith("tx-") for n in names)}))
"""


def _threads(mode: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    done = subprocess.run(
        [sys.executable, "-c", PROBE, mode], capture_output=True, text=True, env=env, timeout=120
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_importing_the_product_leaves_zenoh_alone_and_the_entry_points_call_gives_one_of_each() -> None:
    unset, mission = _threads("import"), _threads("set")
    assert unset["before"] is None and mission["before"] is None  # an import changes nothing
    assert unset["rx"] > 1  # Zenoh's own sizing
    assert (mission["rx"], mission["tx"]) == (1, 1)
