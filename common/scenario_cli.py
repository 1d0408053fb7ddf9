"""The scenario flags every entry point shares (``--scenario`` and the usual overrides)."""

from __future__ import annotations

import argparse
import json
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from common import plugins
from common import scenario as scn


def agent_ids(n: int) -> list[str]:
    """``--agents N``: the ids leader, f1 .. f(N-1)."""
    return ["leader", *(f"f{i}" for i in range(1, n))]


# flag, type, scenario field it overrides, help
OVERRIDES: tuple[tuple[str, type, str, str], ...] = (
    ("--agents", int, "agents.ids", "fly N agents: leader, f1 .. f(N-1) (overrides agents.ids)"),
    ("--formation", str, "formation.kind", "override formation.kind"),
    ("--noise", str, "noise.kind", "override noise.kind"),
    ("--sigma", float, "noise.sigma", "override noise.sigma (noise standard deviation)"),
    ("--seed", int, "seed", "override the scenario seed"),
    ("--duration", float, "time.duration_s", "override time.duration_s (s)"),
    ("--step-deadline", float, "runtime.step_deadline_s", "override runtime.step_deadline_s (s)"),
    ("--drop", float, "links.drop_probability", "override links.drop_probability (fault study)"),
    ("--delay-ms", float, "links.delay_ms", "override links.delay_ms (fault study)"),
    ("--compiled", bool, "solver.compiled", "set solver.compiled: OCPs as C compiled with cc, cached"),
    ("--plant", str, "plant.model", "override plant.model: the linear model or the nonlinear quadrotor"),
    ("--sensors", str, "sensors.set", "override sensors.set: what the plant publishes to each agent"),
    ("--estimator", str, "estimator.kind", "override estimator.kind (none needs --sensors full_state)"),
    (
        "--plan-model",
        str,
        "solver.plan_model",
        "override solver.plan_model: plan on the linear model or the nonlinear quadrotor (NMPC)",
    ),
    ("--leader-method", str, "solver.leader_method", "override solver.leader_method (daqp: the fast QP)"),
    (
        "--follower-method",
        str,
        "solver.follower_method",
        "override solver.follower_method (gn: the fast one)",
    ),
    (
        "--separation",
        float,
        "safety.separation_m",
        "override safety.separation_m: the least distance kept between agents (m; 0: no constraint)",
    ),
)


def setting(text: str) -> tuple[str, Any]:
    """``--set KEY=VALUE``: a dotted scenario key and a TOML value (``solver.tol=1e-9``,
    ``noise.kind="both"``, ``cost.q_diag=[2, 2]``; a bare word is taken as a string)."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key.strip(), tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        if value.strip().replace("_", "").replace("-", "").isalnum():
            return key.strip(), value.strip()
        raise argparse.ArgumentTypeError(f"{key.strip()}: not a TOML value: {value!r}") from None


def _dest(flag: str) -> str:
    return flag.lstrip("-").replace("-", "_")


def add_scenario_arguments(parser: argparse.ArgumentParser, *, file_default: bool = True) -> None:
    """Add ``--scenario`` and the override flags to ``parser``."""
    group = parser.add_argument_group("scenario")
    group.add_argument(
        "--scenario",
        default=str(scn.DEFAULT_SCENARIO) if file_default else None,
        help="scenario TOML file" + ("" if file_default else " (default: fetch it from the plant)"),
    )
    choices = {
        "--noise": scn.NOISE_KINDS,
        "--formation": plugins.FORMATIONS.names(),
        "--plant": scn.PLANT_MODELS,
        "--plan-model": scn.PLAN_MODELS,
        "--sensors": scn.SENSOR_SETS,
        "--estimator": plugins.ESTIMATORS.names(),
        "--leader-method": plugins.LEADER_METHODS.names(),
        "--follower-method": plugins.FOLLOWER_METHODS.names(),
    }
    for flag, kind, _field, text in OVERRIDES:
        if kind is bool:  # a switch that only ever turns the field on; unset leaves the file's value
            group.add_argument(flag, action="store_const", const=True, default=None, help=text)
            continue
        extra = {"choices": choices[flag]} if flag in choices else {}
        group.add_argument(flag, type=kind, help=text, **extra)
    add_set_argument(
        group,
        "set any scenario key (dotted, a TOML value), e.g. --set safety.confidence_sigmas=3; repeatable",
    )


def add_set_argument(parser: argparse.ArgumentParser | argparse._ArgumentGroup, text: str) -> None:
    """``--set KEY=VALUE`` (repeatable, into ``args.settings`` as (key, value) pairs)."""
    parser.add_argument(
        "--set", type=setting, action="append", default=[], metavar="KEY=VALUE", dest="settings", help=text
    )


def overrides_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The dotted-key overrides the flags ask for (unset flags are left out)."""
    wanted = {field: getattr(args, _dest(flag)) for flag, _k, field, _h in OVERRIDES}
    if wanted["agents.ids"] is not None:
        wanted["agents.ids"] = agent_ids(wanted["agents.ids"])
    out = {k: v for k, v in wanted.items() if v is not None}
    out.update(dict(getattr(args, "settings", None) or []))  # --set is the last word
    return out


def scenario_flags(args: argparse.Namespace) -> tuple[str, ...]:
    """``--scenario FILE`` and the set override flags, to hand on to another process."""
    out = ["--scenario", str(Path(args.scenario).resolve())]
    for flag, _kind, _field, _help in OVERRIDES:
        value = getattr(args, _dest(flag))
        if value is True:
            out.append(flag)
        elif value is not None:
            out += [flag, str(value)]
    return (*out, *setting_args(dict(getattr(args, "settings", None) or [])))


def setting_args(overrides: Mapping[str, Any]) -> tuple[str, ...]:
    """Dotted-key overrides as ``--set KEY=VALUE`` flags (what :func:`setting` reads back)."""
    return tuple(flag for key, value in overrides.items() for flag in ("--set", f"{key}={_toml(value)}"))


def _toml(value: Any) -> str:
    """A value as TOML writes it (what :func:`setting` reads back)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        # JSON's escapes are TOML's basic string's; TOML also wants DEL escaped
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):  # an inline table (a cost.terms entry)
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml(v)}" for k, v in value.items()) + "}"
    return repr(value)


def scenario_toml(scenario: scn.Scenario) -> str:
    """The effective scenario as a TOML file, every key written (a key a file leaves out
    takes its default: the value of the field in common/scenario.py)."""
    top, tables = [], []
    for key, value in scn.to_dict(scenario).items():
        if isinstance(value, dict):
            tables.append(f"\n[{key}]")
            tables += [f"{_toml_key(k)} = {_toml(v)}" for k, v in value.items()]
        else:
            top.append(f"{_toml_key(key)} = {_toml(value)}")
    return "\n".join(top + tables) + "\n"


def _toml_key(key: str) -> str:
    """A table key as TOML writes it: bare where it may be, else quoted."""
    bare = key and all(c.isascii() and (c.isalnum() or c in "-_") for c in key)
    return key if bare else _toml(key)


def scenario_from_args(args: argparse.Namespace) -> scn.Scenario:
    """Load ``--scenario`` with the override flags applied; raises ScenarioError."""
    return scn.load(args.scenario, overrides_from_args(args))


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every flag's default in its help, once: not for a flag whose help already names its
    default, nor for one without a default (``None``, a switch's ``False``, a repeatable
    flag's empty list)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text or action.default in (None, False, [], argparse.SUPPRESS):
            return text
        return super()._get_help_string(action)
