"""Plug-ins (common/plugins.py): the built-in names, an unknown name named with the known
ones, and a separately installed package adding a formation and an estimator through an
entry point in its metadata, with no edit to ours."""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path

import numpy as np
import pytest

from agents.controller import AgentController
from agents.estimator import Estimate, IdentityEstimator, KalmanFilter, build_estimator
from common import plugins
from common import scenario as scn
from common.formation import Formation
from common.scenario_cli import add_scenario_arguments


def test_the_built_in_names_in_their_order() -> None:
    assert plugins.ESTIMATORS.names() == ("kalman", "ekf", "none")
    shapes = (
        "triangle",
        "wedge",
        "line_abreast",
        "line_trail",
        "polygon",
        "slots",
        "tetrahedron",
        "cone",
        "ring",
        "triangle_in_plane",
    )
    assert plugins.FORMATIONS.names() == shapes
    assert plugins.LEADER_METHODS.names() == ("ipopt", "piqp", "daqp", "rti")
    assert plugins.FOLLOWER_METHODS.names() == ("ipopt", "sqp", "gn", "rti")


@pytest.mark.parametrize(
    ("field", "value", "listed"),
    [
        ("estimator.kind", "ukf", "registered: kalman, ekf, none"),
        ("formation.kind", "diamond", "registered: triangle, wedge"),
        ("solver.leader_method", "gn", "registered: ipopt, piqp, daqp"),
        ("solver.follower_method", "daqp", "registered: ipopt, sqp, gn"),
    ],
)
def test_an_unknown_name_is_one_line_naming_the_field_and_the_registered_ones(
    field: str, value: str, listed: str
) -> None:
    with pytest.raises(scn.ScenarioError) as err:
        scn.load(overrides={field: value})
    assert err.value.path == field and listed in err.value.reason and "\n" not in str(err.value)


def test_the_built_in_factories_are_the_ones_the_scenario_names(paper: scn.Scenario) -> None:
    x0 = paper.initial_states()["leader"]
    assert isinstance(build_estimator(paper, x0), KalmanFilter)
    full = scn.load(overrides={"estimator.kind": "none", "sensors.set": "full_state"})
    assert isinstance(build_estimator(full, x0), IdentityEstimator)
    assert plugins.LEADER_METHODS.load("ipopt") is None  # the OCP builds its reference method


PLUGIN = '''
from common.formation import from_offsets
from agents.estimator import identity_estimator

def diamond(leader, followers, *, spacing_m, d_leader_follower_m, d_follower_follower_m, slots):
    """Followers in a column straight below the leader, spacing_m apart."""
    return from_offsets(leader, followers, [(0.0, -spacing_m * (i + 1)) for i in range(len(followers))])

def echo(scenario, x0):
    return identity_estimator(scenario, x0)
'''


@pytest.fixture
def installed(install_plugin) -> Path:
    """A package installed beside ours declaring a formation, an estimator and one entry
    whose module does not exist."""
    return install_plugin(
        "swarm_extras",
        textwrap.dedent(PLUGIN),
        {
            "quad_formation.formations": {"diamond": "swarm_extras:diamond"},
            "quad_formation.estimators": {"echo": "swarm_extras:echo", "missing": "swarm_extras_gone:make"},
        },
    )


def test_an_installed_package_adds_a_formation_the_scenario_flies(installed: Path) -> None:
    assert plugins.FORMATIONS.names()[-1] == "diamond"
    s = scn.load(overrides={"formation.kind": "diamond", "formation.spacing_m": 0.4})
    geometry = s.formation_geometry(s.leader, 0.0)
    assert isinstance(geometry, Formation)
    assert geometry.offset("f1") == pytest.approx((0.0, -0.4))
    assert geometry.offset("f2") == pytest.approx((0.0, -0.8))


def test_what_flew_names_the_plug_in_and_its_distribution(installed: Path) -> None:
    from common.configuration import flown_configuration, one_line
    from mission.closed_loop import closed_loop_metrics, run_closed_loop

    s = scn.load(overrides={"formation.kind": "diamond", "time.duration_s": 0.2, "noise.kind": "none"})
    config = flown_configuration(s)
    assert config["formation"] == {"name": "diamond", "from": "swarm-extras 0.1"}
    assert config["estimator"] == {"name": "kalman", "from": "built-in"}
    assert "formation diamond (swarm-extras 0.1)" in one_line(config)
    doc = closed_loop_metrics(s, run_closed_loop(s), run="flown")
    assert doc["configuration"] == config


def test_an_installed_estimator_is_named_by_the_cli_and_flies_in_the_controller(installed: Path) -> None:
    parser = argparse.ArgumentParser()
    add_scenario_arguments(parser)
    choices = next(a.choices for a in parser._actions if a.option_strings == ["--estimator"])
    assert "echo" in choices and "missing" in choices
    s = scn.load(overrides={"estimator.kind": "echo", "sensors.set": "full_state"})
    assert isinstance(build_estimator(s, s.initial_states()["f1"]), IdentityEstimator)


def test_a_broken_plug_in_is_named_with_its_target_and_reason(installed: Path) -> None:
    s = scn.load(overrides={"estimator.kind": "missing"})  # the name is registered
    named = r"estimator 'missing' \(swarm_extras_gone:make\) cannot be loaded"
    with pytest.raises(plugins.PluginError, match=named):
        build_estimator(s, s.initial_states()["f1"])


class _Counting:
    """An estimator handed in: the Kalman filter, its calls counted."""

    def __init__(self, inner: KalmanFilter) -> None:
        self.inner, self.steps = inner, 0

    def restart(self, y: np.ndarray) -> None:
        self.inner.restart(y)

    def step(self, y, applied, intervals=1, hold=None, later=None, flown=True) -> Estimate:
        self.steps += 1
        return self.inner.step(y, applied, intervals, hold, later, flown)


def test_a_controller_observes_with_an_estimator_handed_in(paper: scn.Scenario) -> None:
    x0 = paper.initial_states()["leader"]
    mine = _Counting(build_estimator(paper, x0))
    ctl = AgentController(paper, "leader", estimator=mine)
    default = AgentController(paper, "leader")
    reading = paper.sensor_model().C @ x0 + 0.05
    ours, theirs = ctl.observe(0, reading), default.observe(0, reading)
    np.testing.assert_array_equal(ours.state, theirs.state)  # the same filter, called by the controller
    assert mine.steps == 1 and ours.state[0] != x0[0]
