"""docker-compose.yml and the Dockerfile, checked statically (no Docker engine runs here)."""

from __future__ import annotations

import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest
import yaml

from common import scenario as scn
from lab.netlab import lab_specs
from mission.compose import hosts_compose_yaml
from mission.launcher import hosts_of, mission_commands

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_services_are_the_launcher_commands(compose: dict) -> None:
    agents = scn.load().agents.ids
    expected = mission_commands(
        agents,
        scenario_args=("--scenario", "/scenarios/paper.toml"),
        topology="router",
        host="zenoh",
        port=7447,
        run="mission",
        out="/runs",
        python="python",
        pki="/pki",
        pki_per_process=False,
    )
    expected = {s.name: list(s.argv) for s in expected if s.name != "router"}
    services = compose["services"]
    assert set(services) == {"pki", "zenoh", *expected}
    for name, argv in expected.items():
        assert services[name]["command"] == argv, name
    assert {n for n in services if n not in ("pki", "zenoh", "plant", "logger")} == set(agents)


def test_every_command_is_a_real_entry_point(compose: dict) -> None:
    for name, svc in compose["services"].items():
        if name == "zenoh":
            continue
        cmd = svc["command"]
        if name == "pki":  # the console script of the package: `formation pki`
            assert cmd[:2] == ["formation", "pki"]
            entry = [sys.executable, "-m", "mission.cli", "pki"]
        else:
            assert cmd[0] == "python"
            entry = [sys.executable, *cmd[1:3]]
        out = subprocess.run([*entry, "--help"], capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, (name, out.stderr)
        flags = [c for c in cmd if c.startswith("--")]
        for flag in flags:
            assert flag in out.stdout, (name, flag)


def test_router_image_pinned_to_installed_zenoh(compose: dict) -> None:
    from runtime.bus import ZENOH_RUNTIME

    image = compose["services"]["zenoh"]["image"]
    assert image == f"eclipse/zenoh:{version('eclipse-zenoh')}"
    assert compose["services"]["zenoh"]["ports"] == ["7447:7447"]
    # zenohd runs Zenoh's own runtime: it is given the thread pools our processes take
    assert compose["services"]["zenoh"]["environment"] == {"ZENOH_RUNTIME": ZENOH_RUNTIME}


def test_roles_mount_scenario_read_only_and_runs_volume(compose: dict) -> None:
    after_pki = {"pki": {"condition": "service_completed_successfully"}}
    for name, svc in compose["services"].items():
        if name in ("zenoh", "pki"):
            continue
        assert "./scenarios:/scenarios:ro" in svc["volumes"] and "runs:/runs" in svc["volumes"]
        assert svc["depends_on"] == after_pki | {"zenoh": {"condition": "service_started"}}
    assert compose["services"]["zenoh"]["depends_on"] == after_pki


@pytest.mark.parametrize("listening", [True, False])
def test_the_routers_healthcheck_holds_exactly_while_its_port_takes_connections(
    compose: dict, listening: bool
) -> None:
    """The probe as the engine runs it (``CMD-SHELL``: ``/bin/sh -c``), on a free port in
    place of 7447; without busybox's nc here it takes its Python branch, the stand-in's."""
    import socket

    kind, probe = compose["services"]["zenoh"]["healthcheck"]["test"]
    assert kind == "CMD-SHELL" and probe.count("7447") == 2
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        port = server.getsockname()[1]
        if listening:
            server.listen()
        else:
            server.close()
        done = subprocess.run(["sh", "-c", probe.replace("7447", str(port))], capture_output=True, timeout=30)
    assert (done.returncode == 0) == listening, done


def test_the_pki_service_makes_every_directory_the_others_mount(compose: dict, tmp_path: Path) -> None:
    """From a fresh clone (no ./pki) `up` first runs the one-shot pki service: its command,
    run here with the container's paths mapped to the checkout's, makes each directory
    another service mounts, with that identity's certificate and key, and writes no key
    of the CA at all; it is the only service given ./pki whole, the others only their own."""
    services = compose["services"]
    pki = services["pki"]
    assert pki["volumes"] == ["./scenarios:/scenarios:ro", "./pki:/pki"] and "depends_on" not in pki
    args = [a.replace("/scenarios/", f"{ROOT}/scenarios/") for a in pki["command"][2:]]
    args[args.index("--out") + 1] = str(tmp_path / "pki")
    done = subprocess.run(
        [sys.executable, "-m", "mission.cli", "pki", *args], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    for name, svc in services.items():
        if name == "pki":
            continue
        (mount,) = [v for v in svc["volumes"] if v.startswith("./pki")]
        source = mount.split(":")[0]
        assert source != "./pki" and not source.startswith("./pki/ca"), name
        identity = source.removeprefix("./pki/")
        here = tmp_path / "pki" / identity
        assert (here / f"{identity}.pem").is_file() and (here / f"{identity}.key").is_file(), name
        assert not (here / "ca.key").exists(), name
    assert list((tmp_path / "pki").rglob("*ca.key")) == []  # --no-ca-key: the CA's key never on disk


def test_the_image_ships_the_package_and_its_runtime_dependencies_only() -> None:
    """Every package of pyproject's list is copied into the build stage and installed
    without the dev extras; the runtime stage takes the venv and the scenarios, nothing of
    a working tree (the .dockerignore keeps .venv, runs/ and pki/ out of the context)."""
    import tomllib

    text = (ROOT / "Dockerfile").read_text()
    packages = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]
    for pattern in packages["include"]:
        pkg = pattern.rstrip("*")
        assert f"COPY {pkg} ./{pkg}" in text, pkg
    assert "pip install --no-cache-dir --quiet ." in text and "[dev]" not in text
    assert text.count("FROM ") == 2 and "COPY --from=build /opt/venv /opt/venv" in text
    assert "COPY scenarios /app/scenarios" in text
    # every command goes through the entrypoint, which drops root (tests/unit/test_container.py)
    from mission.container import IMAGE_UID

    assert 'ENTRYPOINT ["formation-entrypoint"]' in text
    assert f"useradd --uid {IMAGE_UID} --gid {IMAGE_UID}" in text and f"groupadd --gid {IMAGE_UID}" in text
    ignored = set((ROOT / ".dockerignore").read_text().split())
    assert {".venv", "runs", "pki", ".git"} <= ignored


def test_compose_file_is_generated_from_the_scenario() -> None:
    from mission.compose import compose_yaml

    assert (ROOT / "docker-compose.yml").read_text() == compose_yaml(scn.load().agents.ids)


def test_the_helix_compose_file_is_generated_from_its_scenario(tmp_path: Path) -> None:
    """``docker compose -f docker-compose.helix.yml up`` (or ``COMPOSE_FILE=...``) flies
    scenarios/helix.toml: four agents, the plant and the certificates on its file."""
    out = tmp_path / "compose.yml"
    cmd = [
        sys.executable,
        "-m",
        "mission.cli",
        "compose",
        "--scenario",
        str(ROOT / "scenarios" / "helix.toml"),
    ]
    done = subprocess.run([*cmd, "-o", str(out)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert (ROOT / "docker-compose.helix.yml").read_text() == out.read_text()
    services = yaml.safe_load(out.read_text())["services"]
    assert {"leader", "f1", "f2", "f3"} <= set(services)
    for name in ("plant", "pki"):
        assert "/scenarios/helix.toml" in services[name]["command"], name


def test_compose_scales_agents_by_scenario(tmp_path: Path) -> None:
    out = tmp_path / "compose.yml"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "mission.cli",
            "compose",
            "--agents",
            "5",
            "--formation",
            "wedge",
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    services = yaml.safe_load(out.read_text())["services"]
    assert set(services) == {"pki", "zenoh", "plant", "logger", "leader", "f1", "f2", "f3", "f4"}
    for name in ("plant", "pki"):  # certificates for the agents the plant flies
        cmd = services[name]["command"]
        assert cmd[cmd.index("--agents") + 1] == "5" and "/scenarios/paper.toml" in cmd, name


def test_formation_pki_writes_the_routers_access_control_with_every_bound_session_id(tmp_path: Path) -> None:
    """What the compose router loads: the deployment's rules, each single-session identity
    matched by certificate name and its session id, the observer by name alone."""
    import json

    from runtime.acl import access_control
    from runtime.pki import ROUTER_CONFIG, Credentials, make_pki, session_id
    from runtime.query_limits import query_limits

    agents = scn.load().agents.ids
    make_pki(tmp_path, agents, hosts=("zenoh",))
    config = json.loads((tmp_path / "router" / ROUTER_CONFIG).read_text())
    router = Credentials.of("router", tmp_path / "router")
    assert set(config) == {"id", "mode", "listen", "scouting", "transport", "access_control", "downsampling"}
    assert config["downsampling"] == query_limits(agents)  # queries limited per client
    assert config["id"] == session_id(tmp_path / "router" / "router.pem") == router.session_id
    subjects = {s["id"]: s for s in config["access_control"]["subjects"]}
    assert set(subjects) == {"plant", "logger", "observer", *agents}
    for ident in ("plant", "logger", *agents):
        assert subjects[ident]["zids"] == [session_id(tmp_path / ident / f"{ident}.pem")], ident
    assert "zids" not in subjects["observer"]
    creds = Credentials.of("plant", tmp_path / "plant")
    assert config["access_control"] == access_control(agents, session_ids=dict(creds.session_ids))


def test_every_service_speaks_mutual_tls_with_the_mounted_pki(compose: dict, tmp_path: Path) -> None:
    """Secure by default in compose too: the router's one config file (made by formation
    pki) listens on tls/ with client certificates required, every role connects with --pki
    /pki, nothing speaks tcp/."""
    import json

    from runtime.pki import make_pki

    router = compose["services"]["zenoh"]
    assert router["command"] == ["-c", "/pki/router.json5"]  # everything else is in the file
    make_pki(tmp_path, scn.load().agents.ids, hosts=("zenoh",))
    config = json.loads((tmp_path / "router" / "router.json5").read_text())
    assert config["mode"] == "router" and config["listen"]["endpoints"] == ["tls/0.0.0.0:7447"]
    assert config["scouting"]["multicast"]["enabled"] is False
    tls = config["transport"]["link"]["tls"]
    assert tls["enable_mtls"] is True and tls["root_ca_certificate"] == "/pki/ca.pem"
    assert tls["listen_certificate"] == "/pki/router.pem" and tls["listen_private_key"] == "/pki/router.key"
    assert router["volumes"] == ["./pki/router:/pki:ro"]  # its own directory, nothing else
    for name, svc in compose["services"].items():
        text = " ".join(svc["command"])
        assert "tcp/" not in text and "--insecure" not in text, name
        if name not in ("zenoh", "pki"):
            assert svc["command"][svc["command"].index("--pki") + 1] == "/pki", name
            assert f"./pki/{name}:/pki:ro" in svc["volumes"], name  # its own directory
            assert not any(v.startswith("./pki:") for v in svc["volumes"]), name


ZENOHD_FLAGS = {
    "-c",
    "--config",
    "-l",
    "--listen",
    "-e",
    "--connect",
    "-i",
    "--id",
    "--cfg",
    "--no-multicast-scouting",
}
"""zenohd 1.x's flags that take the router's settings (its --help)."""


def test_the_router_command_survives_the_official_images_unquoted_entrypoint(compose: dict) -> None:
    """eclipse/zenoh's /entrypoint.sh is ``exec /$BINARY $@``, unquoted: busybox's shell
    splits every argument at whitespace.  The command must come through it unchanged, and
    hold only flags zenohd knows (it takes no positional argument)."""
    command = compose["services"]["zenoh"]["command"]
    split = subprocess.run(
        ["sh", "-c", 'for a in $@; do printf "%s\\n" "$a"; done', "entrypoint", *command],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.splitlines()
    assert split == command
    flags = [a for a in command if a.startswith("-")]
    assert set(flags) <= ZENOHD_FLAGS and len(flags) == len(command) // 2, command


def test_the_many_hosts_compose_file_runs_the_network_labs_commands() -> None:
    """docs/compose-hosts.yml is `formation compose --hosts` and each of its services runs,
    on the machine its profile names, the command the lab starts in that host's namespace."""
    text = (ROOT / "docs" / "compose-hosts.yml").read_text()
    agents = scn.load().agents.ids
    assert text == hosts_compose_yaml(agents)
    services = yaml.safe_load(text)["services"]
    hosts = hosts_of(agents)
    lab = lab_specs(agents, hosts, Path("/runs"), Path("/pki"), ("--scenario", "/scenarios/paper.toml"))
    assert set(services) == {s.name for s in lab}
    for spec in lab:
        nsenter, netns, python, *argv = spec.argv
        host = netns.removeprefix("--net=/run/netns/")
        # the lab hands each process its own directory; a machine mounts its own at /pki
        argv[argv.index("--pki") + 1] = "/pki"
        assert nsenter == "nsenter" and python == sys.executable
        assert services[spec.name]["profiles"] == [host] and services[spec.name]["command"] == [
            "python",
            *argv,
        ]
        assert services[spec.name]["network_mode"] == "host"
    listens = {s: c["command"][c["command"].index("--listen") + 1] for s, c in services.items()}
    assert listens["plant"] == f"tls/{hosts['plant']}:7447" and listens["f1"] == f"tls/{hosts['f1']}:0"
