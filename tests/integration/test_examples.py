"""The example plug-in package (examples/swarm_extras), installed as a user installs it,
into a directory of its own: its column formation and fixed-gain observer fly in one
process and distributed, with no file of ours edited for them."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.integration]

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "swarm_extras"
FLAGS = ("--formation", "column", "--noise", "localisation", "--duration", "2")


@pytest.fixture(scope="module")
def extras(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """The environment of a process that has swarm-extras installed (pip, into a target
    directory on PYTHONPATH; built from a copy, so the source tree stays clean)."""
    root = tmp_path_factory.mktemp("extras")
    source = shutil.copytree(EXAMPLE, root / "src")
    target = root / "site"
    pip = [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(target)]
    pip.append(str(source))
    done = subprocess.run(pip, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(target), env.get("PYTHONPATH", "")) if p)
    return env


def _sim(env: dict[str, str], out: Path, *flags: str) -> dict:
    cmd = [sys.executable, "-m", "mission.cli", "sim", *FLAGS, *flags, "--quiet", "--json", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr
    return json.loads(out.read_text())


def test_the_installed_names_are_offered_and_unknown_without_the_package(extras: dict[str, str]) -> None:
    helps = subprocess.run(
        [sys.executable, "-m", "mission.cli", "sim", "--help"], capture_output=True, text=True, env=extras
    ).stdout
    assert "column" in helps and "fixed_gain" in helps
    bare = subprocess.run(
        [sys.executable, "-m", "mission.cli", "sim", "--formation", "column"], capture_output=True, text=True
    )
    assert bare.returncode == 2 and "invalid choice: 'column'" in bare.stderr


def test_the_fixed_gain_observer_flies_as_the_kalman_filter_at_its_steady_state(
    extras: dict[str, str], tmp_path: Path
) -> None:
    """The filter starts at its steady-state covariance, so its gain is the observer's fixed
    gain from step 0: the same flight, up to the filter's rounding of its recursion."""
    fixed = _sim(extras, tmp_path / "fixed.json", "--estimator", "fixed_gain")
    kalman = _sim(extras, tmp_path / "kalman.json", "--estimator", "kalman")
    assert fixed["steps"] == kalman["steps"] == 40
    # the filter's covariance drifts off its steady state in the last digits (seen: 1.2e-6)
    assert fixed["tracking_rmse_m"] == pytest.approx(kalman["tracking_rmse_m"], rel=1e-5)
    for pair, value in kalman["formation_rmse_m"].items():
        assert fixed["formation_rmse_m"][pair] == pytest.approx(value, rel=1e-5)


def test_the_column_flown_distributed_equals_the_single_process_flight(
    extras: dict[str, str], tmp_path: Path
) -> None:
    """`formation up` (a process per agent over Zenoh, lockstep) with the plug-ins equals
    `formation sim` with them, as the built-ins do (tests/integration/test_mission.py)."""
    alone = _sim(extras, tmp_path / "sim.json", "--estimator", "fixed_gain")
    up = [sys.executable, "-m", "mission.cli", "up", *FLAGS, "--estimator", "fixed_gain"]
    up += ["--run", "column", "--out", str(tmp_path / "runs"), "--quiet"]
    done = subprocess.run(up, capture_output=True, text=True, timeout=300, env=extras)
    assert done.returncode == 0, done.stderr
    doc = json.loads((tmp_path / "runs" / "column" / "metrics.json").read_text())
    assert doc["steps_completed"] == 40
    assert doc["tracking_rmse_m"] == pytest.approx(alone["tracking_rmse_m"], rel=1e-9)
    for pair, value in alone["formation_rmse_m"].items():
        assert doc["formation_rmse_m"][pair] == pytest.approx(value, rel=1e-9)


CRUISE = 'cost.terms=[{kind = "cruise_speed", weight = 2.0, values = [0.3], roles = "followers"}]'


def test_the_cruise_speed_term_reaches_ipopt_and_gauss_newton_and_daqp_refuses_it(
    extras: dict[str, str], tmp_path: Path
) -> None:
    """The term (least squares, not quadratic) moves the followers' flight; Gauss-Newton
    flies it as Ipopt does; on the leader (``roles = "all"``) DAQP refuses it in one line."""
    plain = _sim(extras, tmp_path / "plain.json")
    ipopt = _sim(extras, tmp_path / "ipopt.json", "--set", CRUISE)
    gn = _sim(extras, tmp_path / "gn.json", "--set", CRUISE, "--set", 'solver.follower_method="gn"')
    assert abs(ipopt["formation_rmse_m"]["f1"] - plain["formation_rmse_m"]["f1"]) > 1e-4
    for f, value in ipopt["formation_rmse_m"].items():
        assert gn["formation_rmse_m"][f] == pytest.approx(value, abs=1e-4), f
    on_all = CRUISE.replace('"followers"', '"all"')
    cmd = [
        sys.executable,
        "-m",
        "mission.cli",
        "sim",
        *FLAGS,
        "--set",
        on_all,
        "--set",
        'solver.leader_method="daqp"',
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=extras)
    assert done.returncode == 2, done.stderr
    assert (
        "cost.terms[0]: cost term 'cruise_speed' is not quadratic: method 'daqp' cannot take it"
        in done.stderr
    )
    assert "Traceback" not in done.stderr


def test_a_plug_ins_options_fly_from_the_command_line_alike_in_sim_and_up(
    extras: dict[str, str], tmp_path: Path
) -> None:
    """``formation.options`` as an inline table through ``--set``: checked by the plug-in at
    load (a bad one named, exit 2), taken by its factory, handed on by ``formation up`` to
    every process, and named in metrics.json with the package's version."""
    lean = ["--set", "formation.options={lean_m = 0.2}"]
    bad = subprocess.run(
        [sys.executable, "-m", "mission.cli", "sim", *FLAGS, "--set", "formation.options={lean = 1}"],
        capture_output=True,
        text=True,
        env=extras,
    )
    assert bad.returncode == 2 and "formation.options.lean: unknown option" in bad.stderr
    alone = _sim(extras, tmp_path / "sim.json", *lean, "--out", str(tmp_path / "runs"), "--run", "sim")
    up = [
        sys.executable,
        "-m",
        "mission.cli",
        "up",
        *FLAGS,
        *lean,
        "--run",
        "up",
        "--out",
        str(tmp_path / "runs"),
    ]
    done = subprocess.run([*up, "--quiet"], capture_output=True, text=True, timeout=300, env=extras)
    assert done.returncode == 0, done.stderr
    doc = json.loads((tmp_path / "runs" / "up" / "metrics.json").read_text())
    assert doc["configuration"]["formation"] == {"name": "column", "from": "swarm-extras 0.1.0"}
    assert doc["configuration"] == alone["configuration"]
    import numpy as np

    with (
        np.load(tmp_path / "runs" / "up" / "trajectories.npz") as a,
        np.load(tmp_path / "runs" / "sim" / "trajectories.npz") as b,
    ):
        f1 = a["states_f1"][0]
        np.testing.assert_allclose(f1[[0, 2]] - a["states_leader"][0][[0, 2]], [-0.2, -0.5], atol=1e-12)
        for agent in ("leader", "f1", "f2"):
            np.testing.assert_allclose(a[f"states_{agent}"], b[f"states_{agent}"], rtol=0, atol=1e-9)


def test_the_input_rate_term_flies_alike_in_sim_and_up_with_the_fast_methods(
    extras: dict[str, str], tmp_path: Path
) -> None:
    """A quadratic term on ``last_input`` (the input applied the step before): DAQP and
    Gauss-Newton take it, and the distributed flight equals the single-process one."""
    rate = ["--set", 'cost.terms=[{kind = "input_rate", weight = 0.01}]']
    fast = ["--leader-method", "daqp", "--follower-method", "gn"]
    plain = _sim(extras, tmp_path / "plain.json", *fast)
    alone = _sim(extras, tmp_path / "sim.json", *rate, *fast)
    assert abs(alone["tracking_rmse_m"] - plain["tracking_rmse_m"]) > 1e-6
    up = [sys.executable, "-m", "mission.cli", "up", *FLAGS, *rate, *fast]
    up += ["--run", "rate", "--out", str(tmp_path / "runs"), "--quiet"]
    done = subprocess.run(up, capture_output=True, text=True, timeout=300, env=extras)
    assert done.returncode == 0, done.stderr
    doc = json.loads((tmp_path / "runs" / "rate" / "metrics.json").read_text())
    assert doc["configuration"]["cost_terms"][0]["from"] == "swarm-extras 0.1.0"
    assert doc["tracking_rmse_m"] == pytest.approx(alone["tracking_rmse_m"], rel=1e-9)
    for pair, value in alone["formation_rmse_m"].items():
        assert doc["formation_rmse_m"][pair] == pytest.approx(value, rel=1e-9)
