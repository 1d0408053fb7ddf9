"""Holding the flight at chosen steps while something outside the mission acts on it.

A lockstep flight takes whatever wall time the machine gives it (a 20 s flight has flown in
2.7 s on an idle machine and in over 20 s on a busy one), so nothing outside the plant can
act "5 s into the flight" by the wall clock.  Instead the plant is told the steps
(``--hold-at 100,140``) and a directory (``--hold-dir DIR``): before it publishes step k's
measurements it writes ``DIR/k.held`` and waits for ``DIR/k.go``, which the outside party
(the network lab: a link cut or healed) writes once its change is in place.  So the change
takes effect exactly at step k, in lockstep and in real time alike, whatever the machine's
speed.  Files, not the bus: the lab runs outside every host's network namespace and holds
no identity of the deployment, but it shares the file system.

With no ``--hold-at`` the plant never looks at the directory: a flight without a lab is
flown exactly as before.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path

POLL_S = 0.001
"""How often a held plant looks for its release (s): a hold costs the step about this much."""


def held_path(directory: Path, step: int) -> Path:
    """The file the plant writes when it holds at ``step``."""
    return directory / f"{step}.held"


def go_path(directory: Path, step: int) -> Path:
    """The file that releases the plant held at ``step``."""
    return directory / f"{step}.go"


def release(directory: Path, step: int) -> None:
    """Release the plant held at ``step`` (the outside party's side)."""
    _touch(go_path(directory, step))


@dataclass(frozen=True)
class StepGate:
    """Steps at which the plant waits for an outside party before they fly.

    Attributes
    ----------
    directory
        Where the ``k.held`` / ``k.go`` files are written.
    steps
        The steps held at (before their measurements are published).
    timeout_s
        The longest a hold lasts (s): a party that never answers delays the flight by
        this much, never hangs it.
    """

    directory: Path
    steps: frozenset[int]
    timeout_s: float = 300.0

    def hold(self, step: int, stop: threading.Event) -> float | None:
        """Wait at ``step`` until released, stopped or timed out.

        Returns
        -------
        float or None
            How long it held (s), or None if ``step`` is not held at.  A hold that timed
            out returns its ``timeout_s``; the caller logs it.
        """
        if step not in self.steps:
            return None
        go = go_path(self.directory, step)
        start = time.monotonic()
        _touch(held_path(self.directory, step))
        deadline = start + self.timeout_s
        while not go.exists() and not stop.is_set() and time.monotonic() < deadline:
            time.sleep(POLL_S)
        return time.monotonic() - start

    def released(self, step: int) -> bool:
        """Whether the hold at ``step`` was released (not timed out or stopped)."""
        return go_path(self.directory, step).exists()


def _touch(path: Path) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text("")
    tmp.replace(path)  # atomic: a reader never sees it half made
