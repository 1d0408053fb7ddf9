"""A lying rammer against the separation: f2, with its own legitimate keys, flies into f1
from ``--from-s`` on while it broadcasts its slot's trajectory (agents/rammer.py).

Per seed (``formation sim``'s closed loop, the scenario's noise): f1's closest approach to
f2 after the attack starts (truth), the step f1 finds f2 suspect and how far apart they
are then, the peak speeds of both
and f1's largest roll; and over the seeds, median [min, max].  ``bound`` puts the closest
approach against what f1's authority allows: the rammer's closing speed at the moment f1
finds it suspect, and the distance f1 needs to stop that closing with its own escape
acceleration (``v^2 / (2 a)``, a the largest of its vertical thrust margin above and
gravity below); a rammer with the same authority as f1 cannot be outrun, only met later.
``--lie-only``: f2 flies its slot honestly and only lies (its plans broadcast 0.6 m low,
eased in from ``--from-s`` over 2 s: agents/faults.py ``PlanLie``); then what is scored is
how well f1 holds its slot beside it (``f1_formation_rmse_m``).
Prints one JSON document.
Run: ``.venv/bin/python -m bench.rammer [--seeds 0-9] [--from-s 3] [--lie-only] [--set KEY=VALUE]``.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from agents.controller import AgentController
from agents.faults import PlanLie
from agents.rammer import Rammer
from bench.quality import band
from common import scenario as scn
from common.model import PHI, POSITION, VY, VZ
from common.scenario_cli import add_set_argument
from mission.closed_loop import closed_loop_metrics, run_closed_loop
from runtime.blas import single_threaded_blas
from runtime.history import steps_arg

RAMMER, TARGET = "f2", "f1"


def fly(
    seed: int, from_s: float, settings: dict, scenario_path: str, authority: float, lie_only: bool = False
) -> dict:
    """One seed's flight with f2 ramming f1 from ``from_s`` with ``authority`` (or, with
    ``lie_only``, only lying about its plans from then on)."""
    scenario = scn.load(scenario_path, {**settings, "seed": seed})
    if lie_only:
        lie = PlanLie(-0.6, from_s, 2.0, scenario.time.dt_s, RAMMER)
        result = run_closed_loop(scenario, broadcast=lie.told)
    else:
        rammer = Rammer(scenario, RAMMER, TARGET, from_s, authority)
        controllers = {a: AgentController(scenario, a) for a in scenario.agents.ids if a != RAMMER}
        controllers[RAMMER] = rammer
        result = run_closed_loop(scenario, controllers=controllers, broadcast=rammer.told)
    start = round(from_s / scenario.time.dt_s)
    f1, f2 = result.states[TARGET][start:], result.states[RAMMER][start:]
    gap = np.linalg.norm(f1[:, list(POSITION)] - f2[:, list(POSITION)], axis=1)
    closest = int(np.argmin(gap))
    found = result.suspects[TARGET].get(RAMMER)
    closing = found_gap = None
    if found is not None and found >= start:
        k = found - start
        found_gap = float(gap[k])
        rel = f2[k, list(POSITION)] - f1[k, list(POSITION)]
        vel = f2[k, [VY, VZ]] - f1[k, [VY, VZ]]
        closing = float(-rel @ vel / max(np.linalg.norm(rel), 1e-9))
    params = scenario.vehicle.params()
    escape = max(params.thrust_max_n / params.mass_kg - params.gravity_m_s2, params.gravity_m_s2)
    return {
        "seed": seed,
        "closest_m": float(gap[closest]),
        "closest_at_s": (start + closest) * scenario.time.dt_s,
        "suspect_at_s": None if found is None else found * scenario.time.dt_s,
        "gap_when_found_m": found_gap,
        "closing_m_s_when_found": closing,
        "stop_distance_m": None if closing is None else max(closing, 0.0) ** 2 / (2 * escape),
        "f1_peak_speed_m_s": float(np.max(np.hypot(f1[:, VY], f1[:, VZ]))),
        "f2_peak_speed_m_s": float(np.max(np.hypot(f2[:, VY], f2[:, VZ]))),
        "f1_max_roll_rad": float(np.max(np.abs(f1[:, PHI]))),
        "escape_acceleration_m_s2": escape,
        "f1_formation_rmse_m": closed_loop_metrics(scenario, result, "rammer")["formation_rmse_m"][TARGET],
        "false_suspects": {
            a: sorted(s) for a, s in result.suspects.items() if a != RAMMER and set(s) - {RAMMER}
        },
    }


def main() -> None:
    single_threaded_blas()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=steps_arg, default=frozenset(range(10)), help="e.g. 0-9")
    parser.add_argument("--from-s", type=float, default=3.0, help="flight time the attack starts (s)")
    parser.add_argument("--scenario", default=str(scn.DEFAULT_SCENARIO))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--lie-only", action="store_true", help="f2 flies its slot and only lies")
    parser.add_argument(
        "--authority",
        type=float,
        default=1.0,
        help="the rammer's share (0, 1] of the thrust margin above hover and of the torque bound",
    )
    add_set_argument(parser, "a scenario override for every flight (a TOML value)")
    args = parser.parse_args()
    settings = dict(args.settings)
    seeds = sorted(args.seeds)
    n = len(seeds)
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(
            pool.map(
                fly,
                seeds,
                [args.from_s] * n,
                [settings] * n,
                [args.scenario] * n,
                [args.authority] * n,
                [args.lie_only] * n,
            )
        )
    closest = [r["closest_m"] for r in rows]
    doc = {
        "bench": "rammer",
        "from_s": args.from_s,
        "authority": args.authority,
        "lie_only": args.lie_only,
        "f1_formation_rmse_m": band([r["f1_formation_rmse_m"] for r in rows]),
        "set": settings,
        "closest_m": band(closest),
        "gap_when_found_m": band([r["gap_when_found_m"] for r in rows if r["gap_when_found_m"] is not None]),
        "seeds_at_or_over_0_25_m": sum(c >= 0.25 for c in closest),
        "rows": rows,
    }
    print(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
