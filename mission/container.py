"""The image's entrypoint, ``formation-entrypoint CMD ...``: CMD never runs as root.

Containers start as root (the engine's default), and what a container is handed is often
root's too: a bind mount the engine made for a missing ``./pki`` on a fresh clone, a new
named volume for ``/runs``.  A ``USER`` line alone would leave the one-shot pki service
unable to write ``./pki`` and the mission unable to write its runs.  So, started as root,
the entrypoint

1. picks the user: the owner of ``/pki`` (the credentials the container is given) when that
   is not root, so certificates a host user made with its own venv stay readable and
   theirs; otherwise the image's own user ``formation`` (uid 10001);
2. gives that user the writable state directories it is handed (``/pki`` mounted
   read-write, the pki service's; ``/runs``), leaving read-only mounts alone;
3. drops root (supplementary groups, group, user) and execs CMD, root gone for good.

Started as any other user (``docker run --user 1000``), it execs CMD unchanged.  The
directories are ``FORMATION_CREDENTIALS`` (default ``/pki``) and ``FORMATION_STATE_DIRS``
(``:``-separated, default ``/pki:/runs``).  Only the standard library: it runs before
anything else of the image.
"""

from __future__ import annotations

import os
import pwd
import sys
from dataclasses import dataclass
from pathlib import Path

IMAGE_USER = "formation"
IMAGE_UID = 10001
"""The image's own user and group id (the Dockerfile's ``useradd``): above every host's
ordinary users, so a file it writes on a bind mount is nobody's by accident."""
DEFAULT_CREDENTIALS = "/pki"
DEFAULT_STATE_DIRS = "/pki:/runs"


@dataclass(frozen=True)
class RunAs:
    """Who CMD runs as: numeric ids and a home directory that exists."""

    uid: int
    gid: int
    home: str


def chosen_user(credentials: Path) -> RunAs:
    """The owner of ``credentials`` if it exists and is not root, else the image's user."""
    try:
        st = credentials.stat()
    except FileNotFoundError:
        st = None
    uid, gid = (st.st_uid, st.st_gid) if st is not None and st.st_uid != 0 else (IMAGE_UID, IMAGE_UID)
    try:
        home = pwd.getpwuid(uid).pw_dir
    except KeyError:  # a host user's id, unknown to the image
        home = ""
    return RunAs(uid, gid, home if home and os.path.isdir(home) else "/tmp")


def writable(path: Path) -> bool:
    """A directory that exists on a file system mounted read-write."""
    return path.is_dir() and not os.statvfs(path).f_flag & os.ST_RDONLY


def hand_over(path: Path, user: RunAs) -> None:
    """Make ``path`` and everything under it ``user``'s (symlinks themselves, not their
    targets), each entry looked at once."""

    def own(entry: str) -> None:
        st = os.lstat(entry)
        if (st.st_uid, st.st_gid) != (user.uid, user.gid):
            os.lchown(entry, user.uid, user.gid)

    own(str(path))
    for root, dirs, files in os.walk(path):
        for name in (*dirs, *files):
            own(os.path.join(root, name))


def drop_root(user: RunAs) -> None:
    """Become ``user`` for good: no supplementary groups, its group, its user."""
    os.setgroups([])
    os.setgid(user.gid)
    os.setuid(user.uid)
    try:
        os.setuid(0)
    except PermissionError:
        return
    raise RuntimeError("root could be taken back after dropping it")


def main(argv: list[str] | None = None) -> int:
    """``formation-entrypoint CMD ...``: exec CMD, as a user that is not root."""
    cmd = sys.argv[1:] if argv is None else argv
    if not cmd or cmd[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if cmd else 2
    if os.geteuid() == 0:
        user = chosen_user(Path(os.environ.get("FORMATION_CREDENTIALS", DEFAULT_CREDENTIALS)))
        for name in os.environ.get("FORMATION_STATE_DIRS", DEFAULT_STATE_DIRS).split(":"):
            if name and writable(Path(name)):
                hand_over(Path(name), user)
        drop_root(user)
        os.environ["HOME"] = user.home
    try:
        os.execvp(cmd[0], cmd)
    except OSError as exc:
        print(f"formation-entrypoint: cannot run {cmd[0]!r}: {exc.strerror}", file=sys.stderr)
        return 127
    return 0  # not reached: exec replaced this process


if __name__ == "__main__":
    sys.exit(main())
