"""What flew: the named parts a scenario flies with and where each comes from, for
metrics.json (``configuration``), the flight log's metadata, the console and each
process's start line, so that a figure can be traced to the code that made it."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from typing import Any

from common import plugins
from common.scenario import Scenario

PRODUCT = "quad-formation"


def product_version() -> str:
    """This package's installed version (``"unknown"`` when run from a tree not installed)."""
    try:
        return version(PRODUCT)
    except PackageNotFoundError:
        return "unknown"


def flown_configuration(scenario: Scenario) -> dict[str, Any]:
    """The configuration map: product and version, plant and planning models, the
    estimator, formation, each role's solve method and every cost term from outside, each
    with its origin (built-in, or the plug-in distribution and its version)."""

    def part(registry: plugins.Registry, name: str) -> dict[str, str]:
        return {"name": name, "from": registry.origin(name)}

    solver = scenario.solver
    return {
        "product": f"{PRODUCT} {product_version()}",
        "scenario": scenario.name,
        "plant_model": scenario.plant.model,
        "plan_model": solver.plan_model,
        "estimator": part(plugins.ESTIMATORS, scenario.estimator.kind),
        "formation": part(plugins.FORMATIONS, scenario.formation.kind),
        "methods": {
            "leader": part(plugins.LEADER_METHODS, solver.leader_method),
            "follower": part(plugins.FOLLOWER_METHODS, solver.follower_method),
        },
        "cost_terms": [{**part(plugins.COST_TERMS, t.kind), "roles": t.roles} for t in scenario.cost.terms],
        "noise": scenario.noise.kind,
        "separation_m": scenario.safety.separation_m,
        "right_of_way": scenario.safety.right_of_way,
    }


def one_line(configuration: dict[str, Any]) -> str:
    """The configuration as one line for a console or a log's start line."""

    def named(p: dict[str, str]) -> str:
        return p["name"] if p["from"] == "built-in" else f"{p['name']} ({p['from']})"

    c = configuration
    terms = ", ".join(named(t) for t in c["cost_terms"]) or "none"
    return (
        f"{c['product']}: estimator {named(c['estimator'])}, formation {named(c['formation'])}, "
        f"methods {named(c['methods']['leader'])} / {named(c['methods']['follower'])}, "
        f"plan {c['plan_model']}, plant {c['plant_model']}, cost terms {terms}"
    )
