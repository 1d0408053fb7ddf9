"""Shared fixtures."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from common import scenario as scn


@pytest.fixture(scope="session", autouse=True)
def deployment_pki(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """One CA and a certificate per identity for the whole test session, in a temporary
    directory every process finds through $QUAD_FORMATION_PKI (missions run over mutual
    TLS, as deployed); the environment is restored afterwards."""
    from common.scenario_cli import agent_ids
    from runtime.pki import PKI_ENV, make_pki

    directory = tmp_path_factory.mktemp("pki")
    make_pki(directory, tuple(agent_ids(20)))
    before = os.environ.get(PKI_ENV)
    os.environ[PKI_ENV] = str(directory)
    yield directory
    if before is None:
        os.environ.pop(PKI_ENV, None)
    else:
        os.environ[PKI_ENV] = before


@pytest.fixture(scope="session")
def paper() -> scn.Scenario:
    """The shipped paper scenario, as loaded from scenarios/paper.toml."""
    return scn.load()


@pytest.fixture(scope="session")
def nominal(paper: scn.Scenario) -> scn.Scenario:
    """The paper scenario without noise."""
    return scn.load(overrides={"noise.kind": "none"})
