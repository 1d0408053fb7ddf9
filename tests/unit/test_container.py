"""The image's entrypoint (mission/container.py): the command never runs as root, and the
state directories it is handed become that user's."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from mission.container import IMAGE_UID, RunAs, chosen_user, hand_over, writable

as_root = pytest.mark.skipif(os.geteuid() != 0, reason="changing owners and dropping root needs root")


@pytest.fixture
def tmp_path() -> Iterator[Path]:
    """A directory every user may reach (pytest's own are root's alone, 0700)."""
    path = Path(tempfile.mkdtemp(prefix="entrypoint-", dir="/tmp"))
    path.chmod(0o755)
    yield path
    shutil.rmtree(path)


def _entrypoint(tmp_path: Path, *cmd: str, user: int | None = None) -> subprocess.CompletedProcess:
    """The entrypoint on ``cmd``, started as root or (``user``) already dropped to that id
    before it runs: this interpreter lives under root's home, which others cannot enter."""
    env = os.environ | {
        "FORMATION_CREDENTIALS": str(tmp_path / "pki"),
        "FORMATION_STATE_DIRS": f"{tmp_path / 'pki'}:{tmp_path / 'runs'}:{tmp_path / 'absent'}",
    }
    start = "import os, sys\nfrom mission.container import main\n"
    if user is not None:
        start += f"os.setgroups([]); os.setgid({user}); os.setuid({user})\n"
    argv = [sys.executable, "-c", start + "sys.exit(main(sys.argv[1:]))", *cmd]
    return subprocess.run(argv, env=env, capture_output=True, text=True, timeout=60, cwd=Path.cwd())


def _state(tmp_path: Path) -> None:
    (tmp_path / "pki" / "plant").mkdir(parents=True)
    (tmp_path / "pki" / "plant" / "plant.key").write_text("k")
    (tmp_path / "pki" / "plant" / "plant.key").chmod(0o600)
    (tmp_path / "runs" / "mission").mkdir(parents=True)
    (tmp_path / "runs" / "mission" / "metrics.json").write_text("{}")
    os.symlink("/etc/passwd", tmp_path / "runs" / "link")


@as_root
def test_root_owned_state_goes_to_the_images_user_and_the_command_runs_as_it(tmp_path: Path) -> None:
    """A fresh clone's case: the engine made ./pki and the runs volume, both root's."""
    _state(tmp_path)
    key = tmp_path / "pki" / "plant" / "plant.key"
    done = _entrypoint(tmp_path, "sh", "-c", f'id -u; id -g; id -G; echo "$HOME"; cat {key}')
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [str(IMAGE_UID)] * 3 + ["/tmp", "k"], done.stdout
    for path in [*tmp_path.joinpath("pki").rglob("*"), *tmp_path.joinpath("runs").rglob("*")]:
        assert os.lstat(path).st_uid == IMAGE_UID, path
    assert os.stat("/etc/passwd").st_uid == 0  # a symlink is handed over, never its target


@as_root
def test_credentials_a_host_user_made_keep_their_owner_and_the_command_runs_as_it(tmp_path: Path) -> None:
    """`formation pki` run on the host by uid 1234: its keys (0600) stay 1234's and
    readable, and the runs become 1234's too."""
    _state(tmp_path)
    hand_over(tmp_path / "pki", RunAs(1234, 1234, "/tmp"))
    done = _entrypoint(tmp_path, "sh", "-c", "id -u; cat /proc/self/status | grep ^CapEff")
    assert done.returncode == 0, done.stderr
    uid, caps = done.stdout.splitlines()
    assert uid == "1234" and caps.split() == ["CapEff:", "0000000000000000"], done.stdout  # none left
    assert {os.lstat(p).st_uid for p in tmp_path.joinpath("runs").rglob("*")} == {1234}


@as_root
def test_started_as_another_user_it_runs_the_command_unchanged(tmp_path: Path) -> None:
    _state(tmp_path)
    done = _entrypoint(tmp_path, "id", "-u", user=4321)
    assert done.returncode == 0 and done.stdout.strip() == "4321", done
    assert os.stat(tmp_path / "runs").st_uid == 0  # nothing was handed over


def test_a_command_that_does_not_exist_is_one_line_and_exit_127(tmp_path: Path) -> None:
    done = _entrypoint(tmp_path, "no-such-command-here")
    assert done.returncode == 127 and done.stderr.count("\n") == 1, done
    assert "cannot run 'no-such-command-here'" in done.stderr


def test_no_command_prints_the_help_and_fails(tmp_path: Path) -> None:
    done = _entrypoint(tmp_path)
    assert done.returncode == 2 and "never runs as root" in done.stdout


def test_the_user_is_the_credentials_owner_unless_that_is_root(tmp_path: Path) -> None:
    assert chosen_user(tmp_path / "absent").uid == IMAGE_UID
    st = tmp_path.stat()
    assert chosen_user(tmp_path).uid == (IMAGE_UID if st.st_uid == 0 else st.st_uid)
    assert writable(tmp_path) and not writable(tmp_path / "absent")
