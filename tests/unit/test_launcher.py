"""The mission launcher's start (mission/launcher.py): a hub that never listens."""

from __future__ import annotations

import sys
import time

import pytest

from common.errors import SetupError
from mission.launcher import Mission, ProcessSpec, free_port


def test_a_hub_that_exits_before_listening_is_one_line_naming_its_last_words(tmp_path) -> None:
    """A plant that stops on a bad flag: said at once, in one line, with its own reason."""
    says = "print('plant ERROR scenario error: x'); raise SystemExit(2)"
    hub = ProcessSpec("plant", (sys.executable, "-c", says))
    rest = ProcessSpec("logger", (sys.executable, "-c", "import time; time.sleep(60)"))
    mission = Mission([hub, rest], tmp_path / "logs", free_port())
    start = time.monotonic()
    with pytest.raises(SetupError) as err:
        mission.__enter__()
    assert time.monotonic() - start < 10  # not the 30 s a silent hub is given
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("plant exited 2 before listening") and "scenario error: x" in message
    assert set(mission.procs) == {"plant"}  # nothing else was started
