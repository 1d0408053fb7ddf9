"""The packages' layers (docs/architecture.md, "Packages"): imports go one way, and the
shared domain (common/) knows nothing of Zenoh."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RANK = {
    "common": 0,
    "runtime": 1,
    "agents": 2,
    "plant": 2,
    "recorder": 2,
    "mission": 3,
    "lab": 4,
    "bench": 5,
    "quad_formation": 5,
}
"""A package may import those of a lower rank and itself; not one of its own rank."""


def _imports(path: Path) -> list[str]:
    """Top-level names of every absolute import in ``path`` (lazy ones inside functions too)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [a.name.split(".")[0] for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append(node.module.split(".")[0])
    return out


def test_imports_go_one_way() -> None:
    upward = []
    for package, rank in RANK.items():
        for path in sorted((ROOT / package).rglob("*.py")):
            for name in _imports(path):
                if name in RANK and name != package and RANK[name] >= rank:
                    upward.append(f"{path.relative_to(ROOT)} imports {name}")
    assert upward == []


def test_the_shared_domain_knows_nothing_of_zenoh() -> None:
    found = [
        str(p.relative_to(ROOT)) for p in sorted((ROOT / "common").rglob("*.py")) if "zenoh" in p.read_text()
    ]
    assert found == []
