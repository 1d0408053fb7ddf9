"""``formation report RUN [RUN_B]``: the paper's figures and an animation from a flight log.

Reads only ``RUN/flight.mcap`` (with the scenario stored in it), so it works on a log from
another machine.  Writes PNGs and ``formation.gif`` into ``RUN/report/``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless: no display on CI or a robot's companion computer
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter

from common import scenario as scn
from common.layout import of_states
from recorder import metrics
from recorder.flight_log import FILE_NAME, SCENARIO_METADATA, read_log

COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown")


@dataclass
class FlightData:
    """What a flight log holds, as arrays (samples k = 1..K of truth)."""

    run: str
    scenario: scn.Scenario
    times_s: np.ndarray
    """(K,) simulated times of the truth samples (s)."""
    states: dict[str, np.ndarray]
    """(K, nx) true states per agent (the vehicle's layout: 6 in the plane, 12 in space)."""
    controls: dict[str, np.ndarray]
    """(K, nu) applied inputs per agent (over the interval ending at each sample)."""
    failsafe: dict[str, np.ndarray]
    solve_ms: dict[str, np.ndarray]
    estimates: dict[str, dict[int, dict]]
    """Per agent, the flight log's estimate records by step (empty for logs without them)."""
    readings: dict[str, dict[int, dict[str, float]]]
    """Per agent, its sensors' readings by step, by state name."""

    @property
    def reference(self) -> np.ndarray:
        return self.scenario.reference.trajectory().position(self.times_s)


def read_flight(run_dir: Path) -> FlightData:
    """Decode ``run_dir/flight.mcap``, finished or cut short (raises FileNotFoundError or ValueError)."""
    path = Path(run_dir) / FILE_NAME
    log = read_log(path)
    truth: dict[str, dict[int, dict]] = {}
    estimates: dict[str, dict[int, dict]] = {}
    readings: dict[str, dict[int, dict[str, float]]] = {}
    solve: dict[str, list[float]] = {}
    meta = log.metadata.get(SCENARIO_METADATA)
    scenario_dict = json.loads(meta["toml_dict"]) if meta else None
    for topic, _t_ns, data in log.messages:
        kind = topic.split("/")[1]
        if kind == "truth":
            body = json.loads(data)
            truth.setdefault(body["agent"], {})[body["step"]] = body
        elif kind == "control":
            body = json.loads(data)
            # flight logs written before the message registry carry solve_ms
            solve_ms = body["solve_s"] * 1e3 if "solve_s" in body else body["solve_ms"]
            solve.setdefault(body["agent"], []).append(solve_ms)
        elif kind == "estimate":
            body = json.loads(data)
            estimates.setdefault(body["agent"], {})[body["step"]] = body
        elif kind == "measurement":
            body = json.loads(data)
            readings.setdefault(body["agent"], {})[body["step"]] = _reading(body)
    if scenario_dict is None:
        raise ValueError(f"{path}: no scenario metadata")
    scenario = scn.from_dict(scenario_dict)
    layout = scenario.layout
    steps = sorted(set.intersection(*(set(d) for d in truth.values()))) if truth else []
    if not steps:
        raise ValueError(f"{path}: no truth messages")
    states = {
        a: np.array([[d[k]["state"][n] for n in layout.state_names] for k in steps]) for a, d in truth.items()
    }
    controls = {
        a: np.array([[d[k]["control"][n] for n in layout.input_names] for k in steps])
        for a, d in truth.items()
    }
    failsafe = {a: np.array([d[k]["failsafe"] for k in steps]) for a, d in truth.items()}
    return FlightData(
        run=Path(run_dir).name,
        scenario=scenario,
        times_s=np.asarray(steps) * scenario.time.dt_s,
        states=states,
        controls=controls,
        failsafe=failsafe,
        solve_ms={a: np.asarray(v) for a, v in solve.items()},
        estimates=estimates,
        readings=readings,
    )


def _reading(body: dict[str, Any]) -> dict[str, float]:
    """A measurement record's readings by state name (logs before honest sensors carried
    the whole ``state``)."""
    if "values" in body:
        return dict(zip(body["observed"], body["values"], strict=True))
    return dict(body["state"])


def estimation_errors(d: FlightData, agent: str) -> dict[str, np.ndarray]:
    """Per position axis, (steps, estimate - truth, 2 sigma, reading - truth) of ``agent``
    at the steps that have truth and an estimate (m)."""
    truth = {round(t / d.scenario.time.dt_s): x for t, x in zip(d.times_s, d.states[agent], strict=True)}
    est = d.estimates.get(agent, {})
    steps = np.array(sorted(set(est) & set(truth)), dtype=int)
    out = {}
    layout = d.scenario.layout
    for i in layout.position:
        name = layout.state_names[i]
        true = np.array([truth[k][i] for k in steps])
        fix = np.array([d.readings.get(agent, {}).get(k, {}).get(name, np.nan) for k in steps])
        out[name] = np.array(
            [
                steps,
                np.array([est[k]["state"][name] for k in steps]) - true,
                2 * np.sqrt([est[k]["covariance_diag"][name] for k in steps]),
                fix - true,
            ]
        )
    return out


def plot_estimates(d: FlightData, out: Path) -> Path | None:
    """Each agent's position estimate and its fixes against the truth (errors, m), with the
    filter's own 2-sigma band; None for a flight log without estimates."""
    agents = [a for a in d.scenario.agents.ids if d.estimates.get(a)]
    if not agents:
        return None
    dim = d.scenario.layout.dim
    fig, axes = plt.subplots(
        len(agents), dim, figsize=(5 * dim, 2.4 * len(agents)), sharex=True, squeeze=False
    )
    for row, agent in enumerate(agents):
        for col, (name, (steps, err, band, fix)) in enumerate(estimation_errors(d, agent).items()):
            ax = axes[row][col]
            t = steps * d.scenario.time.dt_s
            ax.plot(t, fix, ".", ms=2, color="0.6", label="fix - truth")
            ax.fill_between(t, -band, band, color="tab:blue", alpha=0.15, label="estimate's 2 sigma")
            ax.plot(t, err, color="tab:blue", lw=1, label="estimate - truth")
            rms = np.sqrt(np.nanmean(err**2))
            ax.set_title(f"{agent}: {name} (estimate RMS {rms:.3f} m)", fontsize=9)
            ax.set_ylabel("error [m]")
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"Estimate vs truth vs fixes ({d.run})")
    return _save(fig, out / "estimates.png")


def _pos(x: np.ndarray) -> np.ndarray:
    """The positions (K, dim) of states (K, nx): (y, z) in the plane, (x, y, z) in space."""
    return x[:, list(of_states(x.shape[1]).position)]


def _axes(d: FlightData, figsize: tuple[float, float]) -> tuple[plt.Figure, plt.Axes]:
    """A figure's one plot of positions: the YZ-plane's, or in space a 3D one (x, y, z)."""
    if d.scenario.layout.dim == 2:
        fig, ax = plt.subplots(figsize=figsize)
        ax.set_xlabel("y [m]")
        ax.set_ylabel("z [m]")
        ax.set_aspect("equal", adjustable="datalim")
        return fig, ax
    fig = plt.figure(figsize=(figsize[0], max(figsize[1], 6.0)))
    ax = fig.add_subplot(projection="3d")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    return fig, ax


def _line(ax: plt.Axes, points: np.ndarray, *args: Any, **kwargs: Any) -> Any:
    """A line through ``points`` (K, dim) on a plane's or a 3D axes."""
    return ax.plot(*(points[:, i] for i in range(points.shape[1])), *args, **kwargs)


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_leader_states(d: FlightData, out: Path) -> Path:
    leader = d.scenario.leader
    layout = d.scenario.layout
    ref = d.scenario.reference.trajectory().state(d.times_s)
    rows, cols = (3, 2) if layout.nx == 6 else (4, 3)
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 2.3 * rows), sharex=True)
    for i, ax in enumerate(axes.ravel()):
        ax.plot(d.times_s, d.states[leader][:, i], color="tab:red", label="leader")
        ax.plot(d.times_s, ref[:, i], "k--", lw=1, label="reference")
        ax.set_ylabel(f"{layout.state_names[i]} [{layout.state_units[i]}]")
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(loc="best")
    fig.suptitle(f"Leader state over time ({d.run})")
    return _save(fig, out / "leader_states.png")


def plot_leader_controls(d: FlightData, out: Path) -> Path:
    if d.scenario.layout.kind == "spatial":
        return _plot_rotor_thrusts(d, out)
    leader = d.scenario.leader
    p = d.scenario.vehicle.params()
    u = d.controls[leader]
    t0 = d.times_s - d.scenario.time.dt_s  # an input is applied over [t_k-1, t_k)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    a1.step(t0, u[:, 0], where="post", color="tab:red", label="u1")
    a1.axhline(p.thrust_max_n, color="k", ls="--", lw=1, label=f"bound {p.thrust_max_n:.3f} N")
    a1.axhline(p.hover_thrust_n, color="grey", ls=":", lw=1, label=f"hover m g = {p.hover_thrust_n:.3f} N")
    a1.set_ylabel("thrust u1 [N]")
    a1.legend(loc="best", fontsize=8)
    a2.step(t0, u[:, 1] * 1e6, where="post", color="tab:blue", label="u2")
    for sign in (1, -1):
        a2.axhline(sign * p.torque_max_n_m * 1e6, color="k", ls="--", lw=1)
    a2.set_ylabel("torque u2 [µN m]")
    a2.set_xlabel("t [s]")
    a2.legend(["u2", f"bounds ±{p.torque_max_n_m * 1e6:.2f} µN m"], loc="best", fontsize=8)
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    fig.suptitle(f"Leader control inputs ({d.run})")
    return _save(fig, out / "leader_controls.png")


def _plot_rotor_thrusts(d: FlightData, out: Path) -> Path:
    """In space: the leader's collective thrust, its three torques, and each rotor's
    thrust (the mixer's inverse of its input) against the rotors' box."""
    leader = d.scenario.leader
    p = d.scenario.vehicle.params()
    u = d.controls[leader]
    t0 = d.times_s - d.scenario.time.dt_s
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    a1.step(t0, u[:, 0], where="post", color="tab:red", label="T")
    a1.axhline(p.hover_thrust_n, color="grey", ls=":", lw=1, label=f"hover m g = {p.hover_thrust_n:.3f} N")
    a1.set_ylabel("thrust T [N]")
    for i, name in enumerate(("tau_x", "tau_y", "tau_z"), start=1):
        a2.step(t0, u[:, i] * 1e3, where="post", label=name)
    a2.set_ylabel("torques [mN m]")
    rotors = np.linalg.solve(p.mixer, u.T).T
    for i in range(4):
        a3.step(t0, rotors[:, i], where="post", label=f"rotor {i + 1}")
    for bound in (0.0, p.rotor_thrust_max_n):
        a3.axhline(bound, color="k", ls="--", lw=1)
    a3.set_ylabel("rotor thrust [N]")
    a3.set_xlabel("t [s]")
    for ax in (a1, a2, a3):
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    fig.suptitle(f"Leader inputs and rotor thrusts ({d.run})")
    return _save(fig, out / "leader_controls.png")


def tracking_error(d: FlightData) -> np.ndarray:
    """||Gamma_L - Gamma_r|| at each sample (m)."""
    return np.linalg.norm(_pos(d.states[d.scenario.leader]) - d.reference, axis=1)


def plot_tracking_error(d: FlightData, out: Path) -> Path:
    e = tracking_error(d)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(d.times_s, e, color="tab:red")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("||Γ_L - Γ_r|| [m]")
    ax.set_title(f"Leader tracking error ({d.run}): RMSE {np.sqrt(np.mean(e * e)):.3e} m")
    ax.grid(alpha=0.3)
    return _save(fig, out / "tracking_error.png")


def plot_trajectories(runs: list[FlightData], out: Path) -> Path:
    first = runs[0]
    fig, ax = _axes(first, (9, 4))
    t = np.linspace(0, first.scenario.time.duration_s, 400)
    ref = first.scenario.reference.trajectory().position(t)
    _line(ax, ref, "k--", lw=1, label="reference Γ_r")
    for style, d in zip(("-", ":"), runs, strict=False):
        for c, agent in zip(COLOURS, d.scenario.agents.ids, strict=False):
            label = f"{agent} ({d.run}, noise {d.scenario.noise.kind})"
            _line(ax, _pos(d.states[agent]), style, color=c, label=label)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(
        "Trajectories in the YZ-plane" if first.scenario.layout.dim == 2 else "Trajectories in space"
    )
    return _save(fig, out / "trajectories.png")


def _triangle(ax: plt.Axes, d: FlightData, k: int, alpha: float = 1.0) -> None:
    edges = d.scenario.formation_geometry().edges
    for e in edges:
        a, b = _pos(d.states[e.a])[k], _pos(d.states[e.b])[k]
        _line(ax, np.vstack([a, b]), color="grey", lw=1, alpha=alpha)
    for c, agent in zip(COLOURS, d.scenario.agents.ids, strict=False):
        _line(ax, _pos(d.states[agent])[k : k + 1], "o", color=c, ms=5, alpha=alpha)


def plot_formation_snapshots(d: FlightData, out: Path) -> Path:
    fig, ax = _axes(d, (10, 3.8))
    _line(ax, d.reference, "k--", lw=1, label="reference Γ_r")
    every = max(1, round(1.0 / d.scenario.time.dt_s))
    for k in range(every - 1, len(d.times_s), every):
        _triangle(ax, d, k)
        if d.scenario.layout.dim == 2:
            ax.annotate(
                f"{d.times_s[k]:.0f} s",
                _pos(d.states[d.scenario.leader])[k],
                xytext=(3, 6),
                textcoords="offset points",
                fontsize=7,
            )
        else:
            ax.text(*_pos(d.states[d.scenario.leader])[k], f" {d.times_s[k]:.0f} s", fontsize=7)
    for c, agent in zip(COLOURS, d.scenario.agents.ids, strict=False):
        ax.plot([], [], "o", color=c, label=agent)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(f"Formation every second ({d.run})")
    return _save(fig, out / "formation_snapshots.png")


def distance_errors(d: FlightData) -> dict[str, np.ndarray]:
    """Per edge, ||Gamma_a - Gamma_b|| - d_ab at each sample (m): the metrics' own function."""
    return metrics.distance_errors({a: _pos(x) for a, x in d.states.items()}, d.scenario.formation_geometry())


def plot_distance_errors(d: FlightData, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for c, (name, err) in zip(COLOURS, distance_errors(d).items(), strict=False):
        ax.plot(d.times_s, err, color=c, label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance error [m]")
    ax.set_title(f"Inter-agent distance errors ({d.run})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out / "distance_errors.png")


def separations(d: FlightData) -> dict[str, np.ndarray]:
    """Per pair of agents (every pair), their true distance at each sample (m)."""
    ids = list(d.scenario.agents.ids)
    return {
        f"{a}-{b}": np.linalg.norm(_pos(d.states[a]) - _pos(d.states[b]), axis=-1)
        for i, a in enumerate(ids)
        for b in ids[i + 1 :]
    }


def plot_separations(d: FlightData, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for c, (name, dist) in zip(COLOURS, separations(d).items(), strict=False):
        ax.plot(d.times_s, dist, color=c, label=f"{name} (min {np.nanmin(dist):.3f} m)")
    limit = d.scenario.safety.separation_m
    ax.axhline(limit, color="k", linestyle="--", linewidth=1, label=f"safety.separation_m {limit:.2f} m")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance [m]")
    ax.set_title(f"Separation between agents ({d.run})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out / "separation.png")


def plot_solve_times(d: FlightData, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 3.5))
    all_ms = np.concatenate([v for v in d.solve_ms.values() if v.size]) if d.solve_ms else np.zeros(1)
    bins = np.linspace(0, np.percentile(all_ms, 99) * 1.1 + 1e-9, 40)
    for c, agent in zip(COLOURS, d.scenario.agents.ids, strict=False):
        v = d.solve_ms.get(agent, np.zeros(0))
        ax.hist(
            v,
            bins=bins,
            histtype="step",
            lw=1.6,
            color=c,
            label=f"{agent} (median {np.median(v):.2f} ms)" if v.size else agent,
        )
    ax.set_xlabel("solve time per step [ms] (99th percentile range)")
    ax.set_ylabel("steps")
    ax.set_title(f"Per-agent OCP solve time ({d.run})")
    ax.legend(fontsize=8)
    return _save(fig, out / "solve_times.png")


def animate(d: FlightData, out: Path, frame_every: int = 2, fps: int = 20) -> Path:
    """``formation.gif``: the formation flying the reference, with short trails."""
    dim = d.scenario.layout.dim
    fig, ax = _axes(d, (6.4, 3.0))
    fig.set_dpi(70)
    _line(ax, d.reference, "k--", lw=0.8)
    allxy = np.concatenate([_pos(s) for s in d.states.values()])
    limits = (ax.set_xlim, ax.set_ylim) if dim == 2 else (ax.set_xlim, ax.set_ylim, ax.set_zlim)
    for i, set_limit in enumerate(limits):
        set_limit(allxy[:, i].min() - 0.3, allxy[:, i].max() + 0.3)
    edges = d.scenario.formation_geometry().edges
    empty = np.zeros((0, dim))
    lines = [_line(ax, empty, color="grey", lw=1)[0] for _ in edges]
    dots = {
        a: _line(ax, empty, "o", color=c, ms=6, label=a)[0]
        for c, a in zip(COLOURS, d.scenario.agents.ids, strict=False)
    }
    trails = {
        a: _line(ax, empty, "-", color=c, lw=0.8, alpha=0.6)[0]
        for c, a in zip(COLOURS, d.scenario.agents.ids, strict=False)
    }
    title = ax.set_title("")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()

    def place(artist: Any, points: np.ndarray) -> None:
        if dim == 2:
            artist.set_data(points[:, 0], points[:, 1])
        else:
            artist.set_data_3d(points[:, 0], points[:, 1], points[:, 2])

    def draw(k: int) -> list:
        for line, e in zip(lines, edges, strict=True):
            place(line, np.vstack([_pos(d.states[e.a])[k], _pos(d.states[e.b])[k]]))
        for agent, dot in dots.items():
            xy = _pos(d.states[agent])
            place(dot, xy[k : k + 1])
            place(trails[agent], xy[max(0, k - 20) : k + 1])
        title.set_text(f"{d.run}: t = {d.times_s[k]:.2f} s")
        return [*lines, *dots.values(), *trails.values(), title]

    anim = FuncAnimation(fig, draw, frames=range(0, len(d.times_s), frame_every), blit=False)
    path = out / "formation.gif"
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path


def make_report(run_dirs: list[Path], out: Path | None = None) -> dict[str, Any]:
    """Every figure of the first run (trajectories overlay all runs); returns paths and the
    plotted series the tests compare with the log."""
    runs = [read_flight(r) for r in run_dirs]
    d = runs[0]
    out = Path(out) if out else Path(run_dirs[0]) / "report"
    out.mkdir(parents=True, exist_ok=True)
    files = [
        plot_leader_states(d, out),
        plot_leader_controls(d, out),
        plot_tracking_error(d, out),
        plot_trajectories(runs, out),
        plot_formation_snapshots(d, out),
        plot_distance_errors(d, out),
        plot_separations(d, out),
        plot_solve_times(d, out),
        plot_estimates(d, out),
        animate(d, out),
    ]
    files = [f for f in files if f is not None]
    return {
        "files": files,
        "tracking_error_m": tracking_error(d),
        "distance_errors_m": distance_errors(d),
        "separations_m": separations(d),
    }
