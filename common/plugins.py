"""Named plug-ins: the estimators, formations and solve methods a scenario can name.

Each kind is a :class:`Registry`: the built-in entries, then those any installed package
adds through Python's standard plug-in mechanism, an entry point in its metadata::

    # the other package's pyproject.toml
    [project.entry-points."quad_formation.formations"]
    diamond = "my_swarm.shapes:diamond"

after which ``formation.kind = "diamond"`` validates and flies, with no edit to this
package.  An entry is ``"module:attribute"``, imported only when it is used, so validating
a scenario imports no solver.  What each kind's entry must be (its protocol):

- ``quad_formation.estimators``: ``factory(scenario, x0) -> Estimator``
  (agents/estimator.py :class:`~agents.estimator.Estimator`; x0 the prior state (6,)).
- ``quad_formation.formations``: ``factory(leader, followers, *, spacing_m,
  d_leader_follower_m, d_follower_follower_m, slots) -> Formation``
  (common/formation.py :class:`~common.formation.FormationFactory`).
- ``quad_formation.leader_methods`` and ``quad_formation.follower_methods``:
  ``factory(problem, solver, n_dyn, least_squares) -> solve`` (agents/ocp.py
  :class:`~agents.ocp.SolveMethod`): ``solve`` is called like CasADi's nlpsol; the
  leader's problem is a QP, a follower's is not (its distance terms), hence two groups.
  ``ipopt`` is every role's reference method and fallback, built by the OCP itself.
- ``quad_formation.cost_terms``: ``factory(spec) -> term`` with ``spec`` the
  ``[[cost.terms]]`` table (common/scenario.py :class:`~common.scenario.CostTermSpec`) and
  ``term(trajectory, reference, dt_s) -> TermValue`` (agents/problem.py
  :class:`~agents.problem.CostTerm`), added to every agent's OCP of its roles.

Instances need no registry: ``AgentController(..., estimator=...)`` takes one directly.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

GROUP_PREFIX = "quad_formation."


class UnknownPlugin(ValueError):
    """A name no registry entry has; the message lists the ones it has."""


class PluginError(RuntimeError):
    """A registered entry that cannot be loaded (its package is broken)."""


@dataclass(frozen=True)
class Registry:
    """The named entries of one kind of plug-in (``kind``: what a user calls it)."""

    kind: str
    group: str
    builtins: tuple[tuple[str, str | None], ...]
    """(name, "module:attribute"); None for a name the consumer builds itself (ipopt)."""

    def _installed(self) -> dict[str, Any]:
        builtin = {name for name, _ in self.builtins}
        return {ep.name: ep for ep in entry_points(group=self.group) if ep.name not in builtin}

    def names(self) -> tuple[str, ...]:
        """Every registered name: the built-in ones in their order, then installed ones sorted."""
        return tuple(name for name, _ in self.builtins) + tuple(sorted(self._installed()))

    def check(self, name: str) -> None:
        """Raise :class:`UnknownPlugin` unless ``name`` is registered."""
        if name not in self.names():
            known = ", ".join(self.names())
            raise UnknownPlugin(f"unknown {self.kind} {name!r}; registered: {known}")

    def origin(self, name: str) -> str:
        """Where ``name`` comes from: ``"built-in"``, or the installed distribution that
        registers it and its version (``"my-swarm 0.2.0"``)."""
        if any(builtin == name for builtin, _ in self.builtins):
            return "built-in"
        entry = self._installed().get(name)
        if entry is None:
            self.check(name)
        dist = entry.dist
        return f"{dist.name} {dist.version}" if dist is not None else f"installed ({entry.value})"

    def load(self, name: str) -> Any:
        """The entry registered as ``name`` (None for one the consumer builds itself)."""
        for builtin, target in self.builtins:
            if builtin == name:
                return None if target is None else _resolve(target)
        installed = self._installed()
        if name not in installed:
            self.check(name)
        entry = installed[name]
        try:
            return entry.load()
        except Exception as exc:  # a third party's import error: name it, with its reason
            raise PluginError(f"{self.kind} {name!r} ({entry.value}) cannot be loaded: {exc}") from exc


def _resolve(target: str) -> Any:
    module, _, attribute = target.partition(":")
    return getattr(importlib.import_module(module), attribute)


ESTIMATORS = Registry(
    "estimator",
    GROUP_PREFIX + "estimators",
    (
        ("kalman", "agents.estimator:kalman_filter"),
        ("ekf", "agents.estimator:extended_kalman_filter"),
        ("none", "agents.estimator:identity_estimator"),
    ),
)
FORMATIONS = Registry(
    "formation",
    GROUP_PREFIX + "formations",
    tuple(
        (kind, f"common.formation:{kind}_formation")
        for kind in ("triangle", "wedge", "line_abreast", "line_trail", "polygon", "slots")
    ),
)
LEADER_METHODS = Registry(
    "leader method",
    GROUP_PREFIX + "leader_methods",
    (
        ("ipopt", None),
        ("piqp", "agents.ocp:piqp_method"),
        ("daqp", "agents.ocp:daqp_method"),
        ("rti", "agents.ocp:rti_method"),
    ),
)
COST_TERMS = Registry(
    "cost term",
    GROUP_PREFIX + "cost_terms",
    (("velocity", "agents.cost_terms:velocity_term"),),
)
FOLLOWER_METHODS = Registry(
    "follower method",
    GROUP_PREFIX + "follower_methods",
    (
        ("ipopt", None),
        ("sqp", "agents.ocp:sqp_method"),
        ("gn", "agents.ocp:gn_method"),
        ("rti", "agents.ocp:rti_method"),
    ),
)
