"""The public surface for extensions (quad_formation): everything it names exists, and the
example plug-in package imports nothing of ours but it."""

from __future__ import annotations

import ast
from pathlib import Path

import quad_formation

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
OURS = {"agents", "common", "plant", "recorder", "mission", "lab", "bench"}


def test_every_public_name_is_there() -> None:
    missing = [name for name in quad_formation.__all__ if not hasattr(quad_formation, name)]
    assert missing == []
    assert len(set(quad_formation.__all__)) == len(quad_formation.__all__)


def test_the_examples_import_only_the_public_surface() -> None:
    sources = sorted(EXAMPLES.rglob("*.py"))
    assert sources  # the test reads something
    internal = []
    for path in sources:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            internal += [f"{path.relative_to(EXAMPLES)}: {n}" for n in names if n.split(".")[0] in OURS]
    assert internal == []
