"""Shared fixtures."""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from common import scenario as scn
from runtime.blas import single_threaded_blas

single_threaded_blas()  # as every entry point of the product does: the tests' answers are theirs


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


InstallPlugin = Callable[[str, str, dict[str, dict[str, str]]], Path]


@pytest.fixture
def install_plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[InstallPlugin]:
    """``install(module, source, entries)``: a package installed beside ours for this test,
    as pip would leave it (``module``.py and its dist-info on sys.path), registering
    ``entries`` ({group: {name: "module:attribute"}}) through its metadata alone."""
    modules: list[str] = []

    def install(module: str, source: str, entries: dict[str, dict[str, str]]) -> Path:
        (tmp_path / f"{module}.py").write_text(source)
        dist = module.replace("_", "-")
        info = tmp_path / f"{module}-0.1.dist-info"
        info.mkdir()
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
        sections = (
            f"[{group}]\n" + "".join(f"{name} = {target}\n" for name, target in named.items())
            for group, named in entries.items()
        )
        (info / "entry_points.txt").write_text("\n".join(sections))
        monkeypatch.syspath_prepend(str(tmp_path))
        importlib.invalidate_caches()
        modules.append(module)
        return tmp_path

    yield install
    for module in modules:
        sys.modules.pop(module, None)
