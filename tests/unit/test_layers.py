"""The packages' layers (docs/architecture.md, "Packages"): imports go one way, and the
shared domain (common/) knows nothing of Zenoh."""

from __future__ import annotations

import ast
from collections.abc import Callable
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


def _upward(found: Callable[[Path], list[str]], verb: str) -> list[str]:
    """Every package name ``found`` in a module that is not below the module's own."""
    upward = []
    for package, rank in RANK.items():
        for path in sorted((ROOT / package).rglob("*.py")):
            for name in found(path):
                if name in RANK and name != package and RANK[name] >= rank:
                    upward.append(f"{path.relative_to(ROOT)} {verb} {name}")
    return upward


def test_imports_go_one_way() -> None:
    assert _upward(_imports, "imports") == []


def test_the_shared_domain_knows_nothing_of_zenoh() -> None:
    found = [
        str(p.relative_to(ROOT)) for p in sorted((ROOT / "common").rglob("*.py")) if "zenoh" in p.read_text()
    ]
    assert found == []


def _import_targets(path: Path) -> list[str]:
    """Top-level packages that string constants in ``path`` name as something to import:
    an entry-point target (``"pkg.module:attribute"``) or a dotted module path handed to
    ``importlib.import_module`` (a loophole around :func:`test_imports_go_one_way`)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            text = node.value.strip()
            module = text.partition(":")[0] if ":" in text else ""
            if module and " " not in text and module.replace(".", "").replace("_", "").isalnum():
                out.append(module.split(".")[0])
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "import_module":
            arg = node.args[0] if node.args else None
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                out.append(arg.value.split(".")[0])
    return out


def test_no_module_names_a_higher_package_in_a_string() -> None:
    assert _upward(_import_targets, "names") == []


def test_every_built_in_plug_in_is_this_product_s_own_entry_point() -> None:
    """The registries name no module: each built-in name is an entry point of our own
    distribution (pyproject.toml), and it loads."""
    from common import plugins

    registries = (
        plugins.ESTIMATORS,
        plugins.FORMATIONS,
        plugins.LEADER_METHODS,
        plugins.FOLLOWER_METHODS,
        plugins.COST_TERMS,
    )
    for registry in registries:
        for name in registry.builtins:
            assert registry.origin(name) == "built-in"
            loaded = registry.load(name)
            assert (loaded is None) == (name in registry.consumer_built), (registry.kind, name)
