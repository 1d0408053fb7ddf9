"""The ``formation`` command line: one entry point for every way of flying a mission."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from common.scenario import ScenarioError
from common.scenario_cli import add_scenario_arguments, scenario_from_args
from mission.closed_loop import closed_loop_metrics, run_closed_loop
from mission.paper import paper_experiment
from mission.report import paper_table, rmse_table


def _write_json(path: str, doc: dict[str, Any]) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {p}", file=sys.stderr)


def cmd_paper(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    result = paper_experiment(scenario, log=None if args.quiet else lambda m: print(m, file=sys.stderr))
    print(paper_table(result))
    if args.json:
        _write_json(args.json, result)
    return 0


class _Progress:
    """One line, redrawn in place on a terminal; nothing otherwise (the table follows)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and sys.stderr.isatty()

    def __call__(self, k: int, total: int, _decisions: object = None) -> None:
        done = k + 1
        if self.enabled and (done % 10 == 0 or done == total):
            end = "\n" if done == total else ""
            print(f"\rstep {done}/{total}", end=end, file=sys.stderr, flush=True)


def cmd_sim(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    result = run_closed_loop(scenario, warm_start=not args.cold, on_step=_Progress(not args.quiet))
    doc = closed_loop_metrics(scenario, result, run=args.run)
    print(
        rmse_table(
            doc, title=f"formation sim: {scenario.name}, noise {scenario.noise.kind}, seed {scenario.seed}"
        )
    )
    if args.json:
        _write_json(args.json, doc)
    return 0


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    parser = argparse.ArgumentParser(
        prog="formation",
        description="Distributed optimal formation control of planar quadrotors (Enwerem, Baras, Romero).",
        formatter_class=fmt,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "paper", help="the paper's open-loop FHOCP and its Table III beside ours", formatter_class=fmt
    )
    add_scenario_arguments(p)
    p.add_argument("--json", metavar="FILE", help="write the metrics documents of every case")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_paper)

    s = sub.add_parser(
        "sim", help="receding-horizon closed loop, every agent in this one process", formatter_class=fmt
    )
    add_scenario_arguments(s)
    s.add_argument("--json", metavar="FILE", help="write the metrics document")
    s.add_argument("--run", default="sim", help="run name recorded in the metrics document")
    s.add_argument("--cold", action="store_true", help="solve every step from a cold start (no warm start)")
    s.add_argument("--quiet", action="store_true", help="no progress line")
    s.set_defaults(func=cmd_sim)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ScenarioError as exc:
        print(f"formation {args.command}: scenario error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"formation {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
