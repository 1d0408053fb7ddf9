"""BusConfig (runtime/bus.py): Zenoh's own settings handed through, as zenoh's tools take them."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from runtime.bus import BusConfig, add_bus_arguments, bus_config_from_args, zenoh_flags, zenoh_setting

QUEUE = "transport/link/tx/queue/congestion_control/drop/wait_before_drop"


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    return parser.parse_args([*argv, "--insecure"])


def test_a_zenoh_setting_is_set_last_over_our_own() -> None:
    bus = bus_config_from_args(
        _args("--zenoh-cfg", f"{QUEUE}:2000", "--zenoh-cfg", "transport/link/tx/lease:3000"), "f1"
    )
    conf = bus.zenoh_config()
    assert json.loads(conf.get_json(QUEUE)) == 2000
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 3000  # over our --lease-ms


def test_a_zenoh_config_file_is_the_base_ours_is_set_over(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text("{ transport: { link: { tx: { lease: 7777, keep_alive: 7 } } } }")
    conf = bus_config_from_args(_args("--zenoh-config", str(path)), "f1").zenoh_config()
    assert json.loads(conf.get_json("transport/link/tx/keep_alive")) == 7  # the file's
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 1000  # ours, over the file's


@pytest.mark.parametrize("text", ["no-colon", ":2000", "key:"])
def test_a_setting_that_is_not_key_value_is_refused_at_parse(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match="KEY:VALUE"):
        zenoh_setting(text)


def test_an_unknown_key_or_a_bad_file_is_one_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="--zenoh-cfg no/such/key:1: Zenoh refused it"):
        BusConfig(zenoh_settings=(("no/such/key", "1"),)).zenoh_config()
    bad = tmp_path / "bad.json5"
    bad.write_text("{ not json")
    with pytest.raises(ValueError, match="not a Zenoh config"):
        BusConfig(zenoh_file=str(bad)).zenoh_config()


def test_queries_are_limited_per_source_by_peers_and_routers_never_by_a_client(
    deployment_pki: Path,
) -> None:
    """A peer's and a router's links are each one source; a client's one link is its
    router's, which carries every source's queries (and limits them itself)."""
    from runtime.pki import Credentials
    from runtime.query_limits import query_limits

    creds = Credentials.of("f1", deployment_pki)
    for mode, limited in (("peer", True), ("router", True), ("client", False)):
        connect = ("tls/127.0.0.1:7447",) if mode == "client" else ()
        conf = BusConfig(mode=mode, connect=connect, tls=creds).zenoh_config()
        got = [
            {k: v for k, v in item.items() if v is not None}
            for item in json.loads(conf.get_json("downsampling"))
        ]
        assert got == (query_limits(creds.agents) if limited else []), mode
    rules = query_limits(("leader", "f1"))[0]
    assert rules["flows"] == ["ingress"] and rules["messages"] == ["query"]  # pushes never
    keys = [r["key_expr"] for r in rules["rules"]]
    assert keys == ["formation/*/scenario", "formation/*/plans/leader", "formation/*/plans/f1"]


_POOLS = """
import collections, os, sys, time
from runtime.bus import BusConfig, open_session
port = sys.argv[1]
listen = BusConfig(mode="peer", connect=(), listen=(f"tcp/127.0.0.1:{port}",), run="pools")
dial = BusConfig(mode="peer", connect=(f"tcp/127.0.0.1:{port}",), run="pools")
with open_session(listen), open_session(dial):
    time.sleep(0.5)
    names = [open(f"/proc/self/task/{t}/comm").read().strip() for t in os.listdir("/proc/self/task")]
    pools = collections.Counter(n.rstrip("0123456789-") for n in names)
    print(pools["rx"], pools["tx"])
"""


@pytest.mark.parametrize(("env", "expected"), [(None, "4 2"), ("(rx: (worker_threads: 3))", "3 1")])
def test_zenohs_thread_pools_are_ours_unless_the_environment_sets_them(
    env: str | None, expected: str
) -> None:
    """Two linked sessions in a fresh interpreter (Zenoh's pools are made once a process):
    4 receiving and 2 sending threads (runtime.bus.ZENOH_RUNTIME), or what ZENOH_RUNTIME says."""
    import os
    import subprocess
    import sys

    from mission.launcher import free_port

    environ = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    if env is not None:
        environ["ZENOH_RUNTIME"] = env
    done = subprocess.run(
        [sys.executable, "-c", _POOLS, str(free_port())],
        env=environ,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == expected


def test_formation_up_hands_its_zenoh_flags_to_every_process(tmp_path: Path) -> None:
    """``formation up --zenoh-config FILE --zenoh-cfg KEY:VALUE`` reaches the router, the
    plant, the logger and each agent, each of which parses it back to the same setting."""
    from mission.cli import build_parser
    from mission.launcher import mission_commands

    conf = tmp_path / "zenoh.json5"
    conf.write_text("{}")
    args = build_parser().parse_args(
        ["up", "--zenoh-config", str(conf), "--zenoh-cfg", f"{QUEUE}:2000", "--insecure"]
    )
    flags = zenoh_flags(args)
    specs = mission_commands(("leader", "f1"), topology="router", zenoh_args=flags)
    assert len(specs) == 5
    for spec in specs:
        argv = list(spec.argv)
        i = argv.index("--zenoh-config")
        assert argv[i + 1] == str(conf.resolve()) and argv[argv.index("--zenoh-cfg") + 1] == f"{QUEUE}:2000"
