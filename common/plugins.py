"""Named plug-ins: the estimators, formations and solve methods a scenario can name.

Each kind is a :class:`Registry`: the built-in entries, then those any installed package
adds through Python's standard plug-in mechanism, an entry point in its metadata::

    # the other package's pyproject.toml
    [project.entry-points."quad_formation.formations"]
    diamond = "my_swarm.shapes:diamond"

after which ``formation.kind = "diamond"`` validates and flies, with no edit to this
package.  An entry is ``"module:attribute"``, imported only when it is used, so validating
a scenario imports no solver.  What each group's entry must be (its protocol; the types
are the public surface's, ``quad_formation``, and docs/extending.md gives each contract):

- ``quad_formation.estimators``: ``factory(scenario, x0) -> Estimator``, x0 the prior
  state (6,).
- ``quad_formation.formations``: ``factory(leader, followers, *, spacing_m,
  d_leader_follower_m, d_follower_follower_m, slots[, options]) -> Formation``
  (:class:`~common.formation.FormationFactory`).
- ``quad_formation.leader_methods`` and ``quad_formation.follower_methods``:
  ``factory(problem, solver, n_dyn, least_squares) -> solve`` (a ``SolveMethod``):
  ``solve`` is called like CasADi's nlpsol; the leader's problem is a QP, a follower's is
  not (its distance terms), hence two groups.  ``ipopt`` is every role's reference method
  and fallback, built by the OCP itself.
- ``quad_formation.cost_terms``: ``factory(spec) -> term`` with ``spec`` the
  ``[[cost.terms]]`` table (:class:`~common.scenario.CostTermSpec`) and
  ``term(trajectory, reference, dt_s) -> TermValue`` (a ``CostTerm``), added to every
  agent's OCP of its roles.

The built-in entries are declared the same way, in this product's own pyproject.toml.
Instances need no registry: ``AgentController(..., estimator=...)`` takes one directly.
"""

from __future__ import annotations

import functools
import sys
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

GROUP_PREFIX = "quad_formation."


class UnknownPlugin(ValueError):
    """A name no registry entry has; the message lists the ones it has."""


class PluginError(RuntimeError):
    """A registered entry that cannot be loaded (its package is broken)."""


OWN_DISTRIBUTION = "quad-formation"
"""The distribution whose entries are the built-in ones (this product's pyproject.toml)."""


@dataclass(frozen=True)
class Registry:
    """The named entries of one kind of plug-in (``kind``: what a user calls it).

    Every entry, built-in or not, is an entry point in ``group``: the built-in ones are
    this product's own (its pyproject.toml), so the registry names no module of any package
    and the layers below the agents hold without exception."""

    kind: str
    group: str
    builtins: tuple[str, ...]
    """The built-in names in the order help lists them."""
    consumer_built: tuple[str, ...] = ()
    """Built-in names with no entry: the consumer builds them itself (ipopt)."""

    def _entries(self) -> dict[str, Any]:
        """Every entry point of the group by name, ours first where a name is taken twice."""
        return _group_entries(self.group, tuple(sys.path))

    def _installed(self) -> dict[str, Any]:
        return {name: ep for name, ep in self._entries().items() if name not in self.builtins}

    def names(self) -> tuple[str, ...]:
        """Every registered name: the built-in ones in their order, then installed ones sorted."""
        return self.builtins + tuple(sorted(self._installed()))

    def check(self, name: str) -> None:
        """Raise :class:`UnknownPlugin` unless ``name`` is registered."""
        if name not in self.names():
            known = ", ".join(self.names())
            raise UnknownPlugin(f"unknown {self.kind} {name!r}; registered: {known}")

    def origin(self, name: str) -> str:
        """Where ``name`` comes from: ``"built-in"``, or the installed distribution that
        registers it and its version (``"my-swarm 0.2.0"``)."""
        if name in self.builtins:
            return "built-in"
        entry = self._installed().get(name)
        if entry is None:
            self.check(name)
        dist = entry.dist
        return f"{dist.name} {dist.version}" if dist is not None else f"installed ({entry.value})"

    def load(self, name: str) -> Any:
        """The entry registered as ``name`` (None for one the consumer builds itself)."""
        if name in self.consumer_built:
            return None
        entry = self._entries().get(name)
        if entry is None:
            if name in self.builtins:
                raise PluginError(
                    f"built-in {self.kind} {name!r} has no entry point in group {self.group!r}: "
                    f"the package is not installed (pip install -e . from its checkout)"
                )
            self.check(name)
        try:
            return entry.load()
        except Exception as exc:  # a third party's import error: name it, with its reason
            raise PluginError(f"{self.kind} {name!r} ({entry.value}) cannot be loaded: {exc}") from exc


@functools.lru_cache(maxsize=64)
def _group_entries(group: str, path: tuple[str, ...]) -> dict[str, Any]:
    """The group's entry points as installed on ``path`` (sys.path): reading every
    distribution's metadata costs about a millisecond, and the formation is looked up at
    every step of a flight's metrics, so it is read once per path."""
    found: dict[str, Any] = {}
    for ep in entry_points(group=group):
        if ep.name not in found or _is_own(ep):
            found[ep.name] = ep
    return found


def _is_own(entry: Any) -> bool:
    dist = entry.dist
    return dist is not None and dist.name.replace("_", "-").lower() == OWN_DISTRIBUTION


ESTIMATORS = Registry("estimator", GROUP_PREFIX + "estimators", ("kalman", "ekf", "none"))
FORMATIONS = Registry(
    "formation",
    GROUP_PREFIX + "formations",
    (
        "triangle",
        "wedge",
        "line_abreast",
        "line_trail",
        "polygon",
        "slots",
        "tetrahedron",
        "cone",
        "ring",
        "triangle_in_plane",
    ),
)
LEADER_METHODS = Registry(
    "leader method", GROUP_PREFIX + "leader_methods", ("ipopt", "piqp", "daqp", "rti"), ("ipopt",)
)
FOLLOWER_METHODS = Registry(
    "follower method", GROUP_PREFIX + "follower_methods", ("ipopt", "sqp", "gn", "rti"), ("ipopt",)
)
COST_TERMS = Registry("cost term", GROUP_PREFIX + "cost_terms", ("velocity",))
