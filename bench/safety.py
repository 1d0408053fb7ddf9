"""Separation over seeds: the least distance between any two agents (truth), with the
separation constraint and without it, for each noise kind.

Each configuration (scenario x noise kind, the constraint off and on) flies ``formation
sim`` for the seeds given and reports, as median [min, max] over the seeds: the least
separation, the leader's tracking RMSE and the worst pair's distance RMSE; and the seeds
whose least separation fell below ``safety.separation_m``.  Without the constraint is
``safety.separation_m = 0`` (no half-planes, no plans of non-neighbours), with it 0.3 m
(or what ``--set safety.separation_m=...`` says).  A scenario with
``formation.changes`` (swap) also reports, per change, how long after it every pair's
distance error, as an RMS over a sliding 1 s window, is back under 0.07 m for good
(``recovery_s``; the flight's end when it never is); one with obstacles (pillar) the least
clearance of any agent from an obstacle's edge.

``leader-killed`` is the distributed mission (every process, lockstep, over Zenoh on
127.0.0.1): the leader SIGKILLs itself at ``--kill-at`` s (``agents.run --crash-at``), the
plant flies its vehicle on in fail-safe, f1 takes the lead and the swarm flies around the
wreck; it reports the handovers too.  Each of its flights takes tens of seconds: use
``--jobs 1`` for it (each mission has five processes on the machine's two cores).

Prints one JSON document to stdout; ``--png FILE`` draws each configuration's per-seed
least separation, and ``--redraw OUT.json ...`` draws the rows of earlier runs' documents
together without flying (``docs/safety.png``).
Run: ``.venv/bin/python -m bench.safety [--jobs 2] [--seeds 0-39] [--noise both] [--set KEY=VALUE]``;
``.venv/bin/python -m bench.safety --scenarios leader-killed --noise process --seeds 0-9 --jobs 1``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from bench.quality import NOISE, SCENARIOS, band, fly_grid, save_figure
from common import scenario as scn
from common.model import POSITION
from common.scenario_cli import add_set_argument, setting_args
from mission.closed_loop import ClosedLoopResult, closed_loop_metrics, run_closed_loops
from mission.launcher import run_mission
from runtime.blas import single_threaded_blas
from runtime.history import steps_arg

SCENARIOS = {
    **SCENARIOS,
    "swap": scn.DEFAULT_SCENARIO.parent / "swap.toml",
    "pillar": scn.DEFAULT_SCENARIO.parent / "pillar.toml",
    "leader-killed": scn.DEFAULT_SCENARIO,
}
DISTRIBUTED = frozenset({"leader-killed"})
"""Scenarios flown as the distributed mission, not ``formation sim``'s closed loop."""
RECOVERED_M = 0.07
"""A pair is back in formation once its distance error's sliding RMS is under this (m)."""
WINDOW_S = 1.0


def recovery_s(scenario: scn.Scenario, states: dict[str, np.ndarray], at_s: float) -> float:
    """How long after ``at_s`` every edge's distance error (the formation in effect after it),
    as a sliding ``WINDOW_S`` RMS, stays under RECOVERED_M to the end (s)."""
    dt = scenario.time.dt_s
    geometry = scenario.formation_geometry(None, at_s)
    pos = {a: s[1:, list(POSITION)] for a, s in states.items()}
    err = np.array([np.linalg.norm(pos[e.a] - pos[e.b], axis=1) - e.distance_m for e in geometry.edges])
    width = max(round(WINDOW_S / dt), 1)
    kernel = np.ones(width) / width
    rms = np.sqrt(np.array([np.convolve(e * e, kernel, mode="full")[: e.size] for e in err])).max(axis=0)
    start = round(at_s / dt)
    bad = np.flatnonzero(rms[start:] >= RECOVERED_M)
    last_bad = start + (bad[-1] + 1 if bad.size else 0)
    return float((last_bad - start) * dt)


def _figures(doc: dict[str, Any], seed: int, solver_failures: int) -> dict[str, Any]:
    """A flight's figures every configuration reports, from its metrics document."""
    return {
        "seed": seed,
        "min_separation_m": doc["min_separation_m"],
        "tracking_rmse_m": doc["tracking_rmse_m"],
        "pair_distance_rmse_m": doc["pair_distance_rmse_m"],
        "solver_failures": solver_failures,
        "suspects": sum(len(found) for found in doc["suspects"].values()),
    }


def fly_seeds(config: dict[str, Any], seeds: list[int]) -> list[dict[str, Any]]:
    """Seeds of one configuration, in order: each seed's figures (a single-process loop's
    controllers built once for them all, mission.closed_loop.run_closed_loops)."""
    if config["scenario"] in DISTRIBUTED:
        return [fly_mission(config, seed) for seed in seeds]
    scenarios = [scn.load(SCENARIOS[config["scenario"]], overrides(config, seed)) for seed in seeds]
    flown = run_closed_loops(scenarios)
    return [figures(s, seed, r) for s, seed, r in zip(scenarios, seeds, flown, strict=True)]


def overrides(config: dict[str, Any], seed: int) -> dict[str, Any]:
    """The scenario settings of one configuration's seed."""
    return {**config["set"], "noise.kind": config["noise"], "seed": seed}


def figures(scenario: scn.Scenario, seed: int, result: ClosedLoopResult) -> dict[str, Any]:
    """One seed's single-process flight: its figures."""
    doc = closed_loop_metrics(scenario, result, run=f"safety-{seed}")
    return {
        **_figures(doc, seed, int(sum(result.failures.values()))),
        "recovery_s": [recovery_s(scenario, result.states, c.at_s) for c in scenario.formation.changes],
        "obstacle_clearance_m": min(doc.get("obstacle_clearance_m", {}).values(), default=float("nan")),
    }


def fly_mission(config: dict[str, Any], seed: int) -> dict[str, Any]:
    """One seed of the distributed mission with the leader killed at ``config["kill_at_s"]``."""
    settings = overrides(config, seed)
    scenario = scn.load(SCENARIOS[config["scenario"]], settings)
    flags = ("--scenario", str(SCENARIOS[config["scenario"]]), *setting_args(settings))
    crash = {scenario.leader: ("--crash-at", str(config["kill_at_s"]))}
    with tempfile.TemporaryDirectory(prefix="bench-safety-") as out:
        codes, doc, wall_s = run_mission(
            scenario.agents.ids, flags, Path(out), f"killed-{seed}", extra_args=crash
        )
    return {
        **_figures(doc, seed, int(sum(doc["solver_fallbacks"].values()))),
        "recovery_s": [],
        "obstacle_clearance_m": float("nan"),
        "handovers": doc["handovers"],
        "steps_completed": doc["steps_completed"],
        "exit_codes": codes,
        "wall_s": wall_s,
    }


def configurations(
    scenarios: list[str], noise: list[str], sets: dict[str, Any], kill_at_s: float = 3.0
) -> list[dict[str, Any]]:
    """Per scenario and noise kind: the constraint off, then on (``sets`` applied to both)."""
    out = []
    for name in scenarios:
        for kind in noise:
            base = {"scenario": name, "noise": kind} | (
                {"kill_at_s": kill_at_s} if name in DISTRIBUTED else {}
            )
            out.append(base | {"constraint": False, "set": {**sets, "safety.separation_m": 0.0}})
            out.append(base | {"constraint": True, "set": {"safety.separation_m": 0.3, **sets}})
    return out


def summarise(config: dict[str, Any], runs: list[dict[str, Any]], separation_m: float) -> dict[str, Any]:
    """One configuration's row: bands over its seeds."""
    recovery = [r["recovery_s"] for r in runs]
    return {
        "scenario": config["scenario"],
        "noise": config["noise"],
        "constraint": config["constraint"],
        "set": config["set"],
        "seeds": len(runs),
        "min_separation_m": band([r["min_separation_m"] for r in runs]),
        "seeds_below_separation": [r["seed"] for r in runs if r["min_separation_m"] < separation_m],
        "tracking_rmse_m": band([r["tracking_rmse_m"] for r in runs]),
        "worst_pair_rmse_m": band([max(r["pair_distance_rmse_m"].values()) for r in runs]),
        "solver_failures": int(sum(r["solver_failures"] for r in runs)),
        "suspects": int(sum(r["suspects"] for r in runs)),
        "recovery_s": [band([rec[i] for rec in recovery]) for i in range(len(recovery[0]))] if runs else [],
        "obstacle_clearance_m": band([r["obstacle_clearance_m"] for r in runs]),
        "per_seed_min_separation_m": [r["min_separation_m"] for r in runs],
    } | _mission_figures(config, runs)


def _mission_figures(config: dict[str, Any], runs: list[dict[str, Any]]) -> dict[str, Any]:
    """A distributed configuration's own: when the lead changed hands, and how the flights ended."""
    if config["scenario"] not in DISTRIBUTED:
        return {}
    return {
        "kill_at_s": config["kill_at_s"],
        "handover_t_s": band([r["handovers"][0]["t_s"] if r["handovers"] else float("nan") for r in runs]),
        "handover_leaders": sorted({h["leader"] for r in runs for h in r["handovers"]}),
        "seeds_incomplete": [r["seed"] for r in runs if r["steps_completed"] != runs[0]["steps_completed"]],
        "wall_s": band([r["wall_s"] for r in runs]),
    }


VEHICLE_M = 0.13
"""A Crazyflie-class quadrotor's span across its rotors (m): closer than this, they touch."""


def draw(rows: list[dict[str, Any]], separation_m: float, path: Path) -> None:
    """Per configuration, each seed's least separation (truth): the constraint off and on."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(8.0, 0.55 * len(rows)), 5))
    rng = np.random.default_rng(0)  # the jitter only spreads the dots
    for i, r in enumerate(rows):
        values = np.asarray(r["per_seed_min_separation_m"])
        x = i + rng.uniform(-0.18, 0.18, values.size)
        colour = "tab:green" if r["constraint"] else "tab:red"
        ax.scatter(x, values, s=9, color=colour, alpha=0.75, linewidths=0)
    ax.axhline(separation_m, color="k", lw=0.8, ls="--", label=f"required separation ({separation_m} m)")
    ax.axhline(
        VEHICLE_M, color="tab:red", lw=0.8, ls=":", label=f"rotor span, Crazyflie class ({VEHICLE_M} m)"
    )
    labels = [
        f"{r['scenario']} {r['noise'][:5]} {'on' if r['constraint'] else 'off'} ({r['seeds']})" for r in rows
    ]
    ax.set_xticks(range(len(rows)), labels, rotation=70, fontsize=7)
    ax.set_ylabel("least separation of any two agents [m]")
    ax.set_ylim(bottom=0)
    ax.set_title("Least separation over seeds (python -m bench.safety): a dot per seed; red: constraint off")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8, loc="lower left")
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> int:
    single_threaded_blas()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=steps_arg, default=frozenset(range(10)), help="e.g. 0-9 or 0-39")
    parser.add_argument("--scenarios", nargs="+", choices=sorted(SCENARIOS), default=["paper"])
    parser.add_argument("--noise", nargs="+", choices=NOISE, default=list(NOISE))
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (the machine has 2 cores)")
    parser.add_argument(
        "--kill-at", type=float, default=3.0, metavar="S", help="leader-killed: flight time of the kill (s)"
    )
    add_set_argument(parser, "a scenario override for every run (a TOML value)")
    parser.add_argument("--png", type=Path, help="draw the per-seed separations to this file")
    parser.add_argument(
        "--redraw",
        type=Path,
        nargs="+",
        metavar="JSON",
        help="draw --png from these earlier outputs (their rows in order) instead of flying",
    )
    args = parser.parse_args(argv)
    if args.redraw:
        if args.png is None:
            parser.error("--redraw needs --png")
        docs = [json.loads(f.read_text()) for f in args.redraw]
        draw([r for d in docs for r in d["rows"]], docs[0]["separation_m"], args.png)
        return 0
    if args.jobs < 1:
        parser.error(f"--jobs must be at least 1, got {args.jobs}")
    sets = dict(args.settings)
    separation_m = float(sets.get("safety.separation_m", 0.3))
    configs = configurations(args.scenarios, args.noise, sets, args.kill_at)
    flown = fly_grid("bench.safety", fly_seeds, configs, sorted(args.seeds), args.jobs)
    rows = [summarise(c, runs, separation_m) for c, runs in zip(configs, flown, strict=True)]
    print(json.dumps({"bench": "safety", "separation_m": separation_m, "rows": rows}, indent=1))
    if args.png is not None:
        draw(rows, separation_m, args.png)
    return 0


if __name__ == "__main__":
    sys.exit(main())
