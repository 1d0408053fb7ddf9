"""Plain-text tables of metrics documents for the terminal."""

from __future__ import annotations

from typing import Any

from common.configuration import one_line


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.3e}"


def rmse_table(doc: dict[str, Any], title: str | None = None) -> str:
    """Leader tracking RMSE, follower formation RMSE, pair distances, solve times, misses."""
    lines = [title] if title else []
    lines.append(
        f"{'agent':<10} {'role':<9} {'RMSE [m]':>11} {'solve median/p95/max [ms]':>28} {'misses':>7}"
    )
    roles = {doc["leader"]: "leader"}
    rmse = {doc["leader"]: doc["tracking_rmse_m"], **doc["formation_rmse_m"]}
    for agent, value in rmse.items():
        s = doc["solve_ms"].get(agent) or {}
        timing = f"{s.get('median', 0):.2f}/{s.get('p95', 0):.2f}/{s.get('max', 0):.2f}" if s else "-"
        lines.append(
            f"{agent:<10} {roles.get(agent, 'follower'):<9} {_fmt(value):>11} {timing:>28} "
            f"{doc['deadline_misses'].get(agent, 0):>7}"
        )
    pairs = ", ".join(f"{k} {_fmt(v)}" for k, v in doc["pair_distance_rmse_m"].items())
    lines.append(f"pair distance RMSE [m]: {pairs}")
    closest = {k: v for k, v in (doc.get("pair_min_separation_m") or {}).items() if v is not None}
    if closest:
        pair = min(closest, key=lambda k: closest[k])
        lines.append(f"min separation [m]: {_fmt(doc['min_separation_m'])} ({pair})")
    rejected = sum(doc.get("rejected_messages", {}).values())
    lines.append(f"steps {doc['steps']}, dt {doc['dt_s']} s, rejected messages {rejected}")
    if "configuration" in doc:
        lines.append(f"flown by {one_line(doc['configuration'])}")
    return "\n".join(lines)


def paper_table(result: dict[str, Any]) -> str:
    """The paper's Table III beside ours."""
    paper = result["paper"]
    cases = ("nominal", "process_noise", "process_noise_replayed")
    head = (
        f"{'RMSE [m]':<8} {'paper nominal':>14} {'ours nominal':>13} {'paper with w':>13} "
        f"{'ours w known':>13} {'ours w replayed':>16}"
    )
    lines = ["Table III: leader tracking RMSE and follower formation RMSE", head]
    ours = {
        c: {result[c]["leader"]: result[c]["tracking_rmse_m"], **result[c]["formation_rmse_m"]} for c in cases
    }
    for agent in ours["nominal"]:
        key = "leader" if agent == result["nominal"]["leader"] else agent
        lines.append(
            f"{agent:<8} {_fmt(paper['nominal'].get(key)):>14} {_fmt(ours['nominal'][agent]):>13} "
            f"{_fmt(paper['process_noise'].get(key)):>13} {_fmt(ours['process_noise'][agent]):>13} "
            f"{_fmt(ours['process_noise_replayed'][agent]):>16}"
        )
    lines.append("w known: the noise realisation is part of each agent's model (the paper's f(x, u, w));")
    lines.append("w replayed: the nominal plan flown open loop on the noisy plant.")
    for c in cases:
        solve = ", ".join(f"{a} {s['median']:.1f} ms" for a, s in result[c]["solve_ms"].items() if s)
        lines.append(f"{c}: solve time per FHOCP (median): {solve}")
    return "\n".join(lines)
