"""The scenario flags every entry point shares (``--scenario`` and the usual overrides)."""

from __future__ import annotations

import argparse
from typing import Any

from common import scenario as scn


def add_scenario_arguments(parser: argparse.ArgumentParser, *, file_default: bool = True) -> None:
    """Add ``--scenario`` and the override flags to ``parser``."""
    group = parser.add_argument_group("scenario")
    group.add_argument(
        "--scenario",
        default=str(scn.DEFAULT_SCENARIO) if file_default else None,
        help="scenario TOML file" + ("" if file_default else " (default: fetch it from the plant)"),
    )
    group.add_argument("--noise", choices=scn.NOISE_KINDS, help="override noise.kind")
    group.add_argument("--sigma", type=float, help="override noise.sigma (noise standard deviation)")
    group.add_argument("--seed", type=int, help="override the scenario seed")
    group.add_argument("--duration", type=float, help="override time.duration_s (s)")


def overrides_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The dotted-key overrides the flags ask for (unset flags are left out)."""
    wanted = {
        "noise.kind": args.noise,
        "noise.sigma": args.sigma,
        "seed": args.seed,
        "time.duration_s": args.duration,
    }
    return {k: v for k, v in wanted.items() if v is not None}


def scenario_from_args(args: argparse.Namespace) -> scn.Scenario:
    """Load ``--scenario`` with the override flags applied; raises ScenarioError."""
    return scn.load(args.scenario, overrides_from_args(args))
