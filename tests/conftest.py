"""Shared fixtures."""

from __future__ import annotations

import pytest

from common import scenario as scn


@pytest.fixture(scope="session")
def paper() -> scn.Scenario:
    """The shipped paper scenario, as loaded from scenarios/paper.toml."""
    return scn.load()


@pytest.fixture(scope="session")
def nominal(paper: scn.Scenario) -> scn.Scenario:
    """The paper scenario without noise."""
    return scn.load(overrides={"noise.kind": "none"})
