"""The mission over emulated links in the network lab (lab/netlab.py): RMSE and step time
against one-way delay and loss on every agent's link.

Prints one JSON document (and with ``--png FILE`` a figure).  Run:
``.venv/bin/python -m bench.network [--delays 0,2,10,20] [--losses 0,0.01,0.05]
[--duration 20] [--lease-ms 1000] [--modes lockstep,realtime] [--png docs/network.png]``.

Lockstep runs use generous deadlines (a late plan is waited for, never replaced), so
their trajectories must equal the loopback flight's: lockstep only costs time.  Real-time
runs tick at dt whatever the links do; late controls are flown on the fail-safe and late
plans aged.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from common import scenario as scn
from lab.netlab import available
from runtime.blas import single_threaded_blas


def unhurried(directory: Path) -> Path:
    """The paper scenario with deadlines long enough that lockstep never gives up on a plan."""
    text = scn.DEFAULT_SCENARIO.read_text()
    text = text.replace("max_wall_time_s = 0.5", "max_wall_time_s = 30.0")
    text = text.replace("step_deadline_s = 2.0", "step_deadline_s = 30.0")
    path = directory / "unhurried.toml"
    path.write_text(text)
    return path


def fly(
    out: Path, scenario: Path, delay_ms: float, loss: float, realtime: bool, duration: float, lease_ms: int
) -> dict:
    """One lab mission; its figures."""
    flags = ["--duration", str(duration), "--noise", "none", *(["--realtime"] if realtime else [])]
    cmd = [sys.executable, "-m", "lab.netlab", "--out", str(out), "--scenario", str(scenario)]
    cmd += ["--link", f"*:{delay_ms}:{loss}", "--lease-ms", str(lease_ms), "--timeout", "600", "--", *flags]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    doc = json.loads((out / "lab" / "metrics.json").read_text()) if done.returncode == 0 else {}
    return {
        "mode": "realtime" if realtime else "lockstep",
        "delay_ms": delay_ms,
        "loss": loss,
        "lease_ms": lease_ms,
        "ok": done.returncode == 0,
        "tracking_rmse_m": doc.get("tracking_rmse_m"),
        "formation_rmse_m": doc.get("formation_rmse_m"),
        "failsafe_steps": doc.get("failsafe_steps"),
        "step_ms_median": doc.get("step_ms", {}).get("median"),
        "wall_s": doc.get("wall_s"),
    }


def main() -> None:
    single_threaded_blas()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--delays", default="0,2,10,20", help="one-way delays, ms, comma-separated")
    parser.add_argument("--losses", default="0,0.01,0.05", help="loss probabilities, comma-separated")
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds a mission flies")
    parser.add_argument(
        "--lease-ms",
        type=int,
        default=1000,
        help="every process's transport lease (ms); raise it over lossy links (docs/deploy.md)",
    )
    parser.add_argument(
        "--modes", default="lockstep,realtime", help="which schemes fly each link: lockstep, realtime or both"
    )
    parser.add_argument("--png", help="write the figure here")
    args = parser.parse_args()
    modes = [m.strip() for m in args.modes.split(",")]
    if not modes or set(modes) - {"lockstep", "realtime"}:
        parser.error(f"--modes: lockstep and/or realtime, got {args.modes!r}")
    reason = available()
    if reason is not None:
        raise SystemExit(reason)
    delays = [float(d) for d in args.delays.split(",")]
    losses = [float(x) for x in args.losses.split(",")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        scenario = unhurried(Path(tmp))
        schemes = [m == "realtime" for m in modes]
        grid = [(d, 0.0, rt) for rt in schemes for d in delays]
        grid += [(0.0, x, rt) for rt in schemes for x in losses if x > 0]
        for i, (delay, loss, realtime) in enumerate(grid):
            row = fly(Path(tmp) / f"run{i}", scenario, delay, loss, realtime, args.duration, args.lease_ms)
            print(json.dumps(row), file=sys.stderr)
            rows.append(row)
    print(json.dumps({"bench": "network", "duration_s": args.duration, "runs": rows}, indent=1))
    if args.png:
        plot(rows, Path(args.png))


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for mode, style in (("lockstep", "o-"), ("realtime", "s--")):
        by_delay = [r for r in rows if r["mode"] == mode and r["loss"] == 0 and r["ok"]]
        by_loss = [r for r in rows if r["mode"] == mode and r["delay_ms"] == 0 and r["ok"]]
        for ax, sel, key in ((axes[0], by_delay, "delay_ms"), (axes[1], by_loss, "loss")):
            xs = [r[key] for r in sel]
            ys = [max(r["formation_rmse_m"].values()) for r in sel]
            ax.plot(xs, ys, style, label=mode)
    axes[0].set(xlabel="one-way delay on every agent's link [ms]", ylabel="worst formation RMSE [m]")
    axes[1].set(xlabel="loss on every agent's link (each way)", ylabel="worst formation RMSE [m]")
    for ax in axes:
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle("The paper mission in the network lab (no noise)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
