"""How far from its place an agent can start and still come back: the region of
attraction of the receding-horizon loop, measured.

For each displacement ``d`` (m), one agent starts ``d`` off its place along y (behind it)
or z (below it), at the formation's velocity (``--at-rest``: hovering still, as its
vehicle's hold leaves it), and the others on theirs.  ``formation sim``'s closed loop
(every agent in this process, each estimator started at the truth, noise off, so one
flight per displacement says it all) flies it.  The leader's error is its distance from
the reference, a follower's its worst distance error to its formation neighbours.  Per
displacement it reports:

- ``settle_s``: from when the displaced agent's error stays under ``--within`` (s after
  the start; null: it never does within the flight);
- ``worst_m``: its largest error over the flight (m), and ``final_m`` at the end;
- ``roll_max_rad``: the largest roll it flew (rad): the paper's loop has no roll bound, so
  a linearised plant lets it roll through a turn where a vehicle would not.

This is what a follower restarted mid-flight meets: it comes back where its vehicle's hold
left it, behind a formation that flew on at the reference's speed (docs/reliability.md).

Prints one JSON document to stdout.
Run: ``.venv/bin/python -m bench.recovery [--scenario FILE] [--agent f1] [--axis y]
[--offsets 0.25,0.5,1,2,4] [--duration 20] [--at-rest]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from common import scenario as scn
from common.model import PHI, POSITION, VY, VZ, Y, Z
from common.scenario_cli import add_set_argument
from mission.closed_loop import run_closed_loop
from recorder.metrics import distance_errors, pair_name
from runtime.blas import single_threaded_blas

WITHIN_M = 0.05
"""An agent is back in its place once its error stays under this (m)."""
AXES = {"y": Y, "z": Z}


def place_error(
    scenario: scn.Scenario, states: dict[str, np.ndarray], agent: str, times_s: np.ndarray
) -> np.ndarray:
    """``agent``'s error per sample (m): the leader's distance from its reference; a
    follower's worst distance error to its formation neighbours (what its cost and the
    formation RMSE measure)."""
    pos = {a: x[:, list(POSITION)] for a, x in states.items()}
    if agent == scenario.leader:
        return np.linalg.norm(pos[agent] - scenario.reference.trajectory().position(times_s), axis=1)
    geometry = scenario.formation_geometry()
    errors = distance_errors(pos, geometry)
    mine = [errors[pair_name(e.a, e.b, list(pos))] for e in geometry.edges if agent in (e.a, e.b)]
    return np.max(np.abs(mine), axis=0)


def settle_time_s(error_m: np.ndarray, times_s: np.ndarray, within_m: float) -> float | None:
    """The time from which ``error_m`` stays under ``within_m`` (s); None if it ends above."""
    outside = np.nonzero(error_m >= within_m)[0]
    if not len(outside):
        return float(times_s[0])
    last = int(outside[-1])
    return None if last == len(error_m) - 1 else float(times_s[last + 1])


def fly_displaced(
    scenario: scn.Scenario, agent: str, axis: str, offset_m: float, within_m: float, at_rest: bool = False
) -> dict[str, Any]:
    """One flight with ``agent`` started ``offset_m`` behind (y) or below (z) its place, at
    the formation's velocity or (``at_rest``) hovering still, as its vehicle's hold leaves it."""
    start = scenario.initial_states()
    start[agent] = start[agent].copy()
    start[agent][AXES[axis]] -= offset_m
    if at_rest:
        start[agent][[VY, VZ]] = 0.0
    result = run_closed_loop(scenario, initial_states=start)
    error = place_error(scenario, result.states, agent, result.times_s)
    return {
        "offset_m": offset_m,
        "settle_s": settle_time_s(error, result.times_s, within_m),
        "worst_m": float(error.max()),
        "final_m": float(error[-1]),
        "roll_max_rad": float(np.abs(result.states[agent][:, PHI]).max()),
    }


def main(argv: list[str] | None = None) -> int:
    single_threaded_blas()
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", type=Path, default=scn.DEFAULT_SCENARIO, help="scenario TOML file")
    parser.add_argument("--agent", default="f1", help="who starts off its place (default f1)")
    parser.add_argument("--axis", choices=sorted(AXES), default="y", help="y: behind its place; z: below it")
    parser.add_argument(
        "--offsets", default="0.25,0.5,1,2,4", help="displacements (m), comma-separated (default %(default)s)"
    )
    parser.add_argument("--duration", type=float, default=20.0, help="flight length (s, default %(default)s)")
    parser.add_argument("--within", type=float, default=WITHIN_M, help="back in place under this (m)")
    parser.add_argument(
        "--at-rest",
        action="store_true",
        help="start it hovering still (a held vehicle), not at the formation's speed",
    )
    add_set_argument(
        parser, "set any scenario key (as formation sim's --set), e.g. --set 'cost.terminal_set=\"none\"'"
    )
    args = parser.parse_args(argv)
    try:
        offsets = [float(x) for x in args.offsets.split(",")]
        overrides = {"noise.kind": "none", "time.duration_s": args.duration, **dict(args.settings)}
        scenario = scn.load(args.scenario, overrides)
    except ValueError as exc:  # a ScenarioError is one, naming the field
        parser.error(str(exc))
    if args.agent not in scenario.agents.ids:
        parser.error(f"--agent: {args.agent!r} is not one of {list(scenario.agents.ids)}")
    rows = []
    for d in offsets:
        rows.append(fly_displaced(scenario, args.agent, args.axis, d, args.within, args.at_rest))
        print(
            f"offset {d} m: settle {rows[-1]['settle_s']} s, worst {rows[-1]['worst_m']:.3g} m",
            file=sys.stderr,
        )
    doc = {
        "scenario": scenario.name,
        "agent": args.agent,
        "axis": args.axis,
        "at_rest": args.at_rest,
        "duration_s": args.duration,
        "within_m": args.within,
        "terminal": scenario.cost.terminal,
        "settings": dict(args.settings),
        "rows": rows,
    }
    json.dump(doc, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
