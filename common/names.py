"""The names of the mission's non-agent processes: their liveliness tokens
(``formation/<run>/alive/<name>``), log files and certificate identities."""

PLANT = "plant"
LOGGER = "logger"
ROUTER = "router"
OBSERVER = "observer"
"""A read-only participant (a viewer, a test harness) the plant can be told to wait for."""
