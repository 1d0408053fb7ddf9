"""Scenario files: the paper's parameters, and every kind of mistake named by its field."""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import scenario as scn
from common.scenario_cli import _toml, add_scenario_arguments, scenario_flags, scenario_from_args, setting


def test_paper_file_holds_tables_i_and_ii(paper: scn.Scenario) -> None:
    p = paper.vehicle.params()
    assert p.mass_kg == 0.028 and p.ixx_kg_m2 == 6.4893e-6 and p.gravity_m_s2 == 9.81
    assert p.thrust_max_n == pytest.approx(1.2 * 0.028 * 9.81)
    assert p.torque_max_n_m == pytest.approx(6.4893e-6 * math.pi / 10)
    assert (paper.noise.mean, paper.noise.sigma) == (0.0, 0.2)
    assert paper.cost.q_diag == paper.cost.r_diag == (1.0, 1.0)
    assert paper.cost.p_diag == paper.noise.process_gain_diag == (1.0,) * 6
    assert paper.cost.beta == 1.0 and paper.time.duration_s == 10.0
    assert paper.formation.d_leader_follower_m == paper.formation.d_follower_follower_m == 0.5
    assert paper.time.steps == 200 and paper.time.horizon_steps == 30
    assert paper.agents.ids == ("leader", "f1", "f2") and paper.leader == "leader"


def test_initial_states(paper: scn.Scenario) -> None:
    x0 = paper.initial_states()
    assert x0["leader"].tolist() == [0.0, 0.5, 1.0, 0.25, 0.0, 0.0]
    for f in paper.followers:
        assert x0[f][[1, 3]].tolist() == [0.5, 0.25]


def test_round_trip_through_dict(paper: scn.Scenario) -> None:
    assert scn.from_dict(scn.to_dict(paper)) == paper


def test_random_leader_is_seeded() -> None:
    leaders = {scn.from_dict({"seed": s, "agents": {"leader": "random"}}).leader for s in range(20)}
    assert leaders == {"leader", "f1", "f2"}
    first = scn.from_dict({"seed": 3, "agents": {"leader": "random"}}).leader
    assert scn.from_dict({"seed": 3, "agents": {"leader": "random"}}).leader == first


BAD = [
    ({"time": {"dt_s": -0.05}}, "time.dt_s", "> 0"),
    ({"time": {"horizon_s": 0.01}}, "time.horizon_s", "shorter than dt_s"),
    ({"vehicle": {"mass_kg": -0.028}}, "vehicle.mass_kg", "> 0"),
    ({"vehicle": {"mass_kg": "heavy"}}, "vehicle.mass_kg", "expected a number"),
    ({"vehicle": {"thrust_max_over_hover": 0.5}}, "vehicle.thrust_max_over_hover", "hold hover"),
    ({"agents": {"ids": ["a", "a", "b"], "leader": "a"}}, "agents.ids", "duplicate"),
    ({"agents": {"leader": "nobody"}}, "agents.leader", "not among"),
    ({"agents": {"ids": ["a", "b", "c", "d"], "leader": "a"}}, "formation", "exactly 2 followers"),
    ({"formation": {"kind": "star"}}, "formation.kind", "unknown formation 'star'; registered: triangle"),
    ({"formation": {"kind": "slots", "slots": [[0.0, 1.0]]}}, "formation", "need 2 slots"),
    ({"noise": {"kind": "loud"}}, "noise.kind", "one of"),
    ({"noise": {"sigma": -1}}, "noise.sigma", ">= 0"),
    ({"cost": {"r_diag": [1.0, 0.0]}}, "cost.r_diag", "positive definite"),
    ({"cost": {"p_diag": [1.0]}}, "cost.p_diag", "6 entries"),
    ({"cost": {"q_diag": "big"}}, "cost.q_diag", "expected a list"),
    ({"solver": {"max_iter": 1.5}}, "solver.max_iter", "integer"),
    ({"time": {"dt": 0.05}}, "time.dt", "unknown key"),
    ({"colour": "red"}, "colour", "unknown key"),
    ({"time": 3}, "time", "expected a table"),
    ({"formation": {"d_leader_follower_m": 0.1}}, "formation.d_leader_follower_m", "exceed"),
]


@pytest.mark.parametrize(("raw", "path", "reason"), BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_mistakes_name_the_field(raw: dict, path: str, reason: str) -> None:
    with pytest.raises(scn.ScenarioError) as info:
        scn.from_dict(raw)
    assert info.value.path == path
    assert reason in info.value.reason


@settings(max_examples=200, deadline=None)
@given(
    section=st.sampled_from(["time", "vehicle", "noise", "cost"]),
    value=st.one_of(
        st.text(max_size=5),
        st.booleans(),
        st.lists(st.integers(), max_size=3),
        st.floats().filter(lambda v: not (math.isfinite(v) and v >= 0)),
    ),
)
def test_any_bad_value_is_a_scenario_error(section: str, value: object) -> None:
    field = {"time": "dt_s", "vehicle": "mass_kg", "noise": "sigma", "cost": "beta"}[section]
    with pytest.raises(scn.ScenarioError) as info:
        scn.from_dict({section: {field: value}})
    assert info.value.path == f"{section}.{field}"


def test_malformed_file_exits_2_with_the_field(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(Path(scn.DEFAULT_SCENARIO).read_text().replace("mass_kg = 0.028", "mass_kg = -1"))
    proc = subprocess.run(
        [sys.executable, "-m", "mission.cli", "sim", "--scenario", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "vehicle.mass_kg" in proc.stderr and "Traceback" not in proc.stderr


def test_not_toml_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[time\n")
    with pytest.raises(scn.ScenarioError, match="not valid TOML"):
        scn.load(bad)


def test_the_method_flags_override_the_file_and_are_handed_on_to_every_process() -> None:
    """``formation up --leader-method daqp --follower-method gn``: the launcher passes the
    flags to each process it starts, and each loads the same solver choice."""
    parser = argparse.ArgumentParser()
    add_scenario_arguments(parser)
    args = parser.parse_args(["--leader-method", "daqp", "--follower-method", "gn"])
    solver = scenario_from_args(args).solver
    assert (solver.leader_method, solver.follower_method) == ("daqp", "gn")
    again = parser.parse_args(list(scenario_flags(args)))
    assert scenario_from_args(again).solver == solver
    with pytest.raises(SystemExit):
        parser.parse_args(["--follower-method", "fatrop"])  # not one of the methods


@given(
    st.one_of(
        st.booleans(),
        st.integers(-(10**9), 10**9),
        st.floats(allow_nan=False),
        st.text(max_size=20),
        st.lists(st.floats(allow_nan=False, allow_infinity=False), max_size=6),
    )
)
def test_a_set_value_survives_being_handed_to_another_process(value) -> None:
    """``--set`` goes on to the other processes as TOML (scenario_flags) and reads back equal."""
    assert setting(f"a.b={_toml(value)}") == ("a.b", list(value) if isinstance(value, list) else value)


@given(
    st.lists(
        st.dictionaries(
            st.text(min_size=1, max_size=8),
            st.one_of(st.floats(allow_nan=False), st.text(max_size=8), st.booleans()),
            max_size=4,
        ),
        max_size=3,
    )
)
def test_an_inline_table_survives_being_handed_to_another_process(value) -> None:
    """``cost.terms=[{kind = "input_rate", weight = 0.01}]``: tables in a list, any key."""
    assert setting(f"cost.terms={_toml(value)}") == ("cost.terms", value)


def test_set_overrides_any_key_and_names_a_bad_one() -> None:
    parser = argparse.ArgumentParser()
    add_scenario_arguments(parser)
    args = parser.parse_args(
        ["--set", "safety.confidence_sigmas=3", "--set", 'noise.kind="both"', "--separation", "0.2"]
    )
    sc = scenario_from_args(args)
    assert (sc.safety.confidence_sigmas, sc.noise.kind, sc.safety.separation_m) == (3.0, "both", 0.2)
    with pytest.raises(scn.ScenarioError, match=r"safety\.nope: unknown key"):
        scenario_from_args(parser.parse_args(["--set", "safety.nope=1"]))


def test_the_triangles_rule_binds_triangles_only() -> None:
    """d_leader_follower_m > d_follower_follower_m / 2 is a triangle's geometry: a wedge
    (or a plug-in's formation) takes its own distances as it likes."""
    tight = {"formation.d_leader_follower_m": 0.2, "formation.d_follower_follower_m": 0.5}
    with pytest.raises(scn.ScenarioError) as err:
        scn.load(overrides=tight)
    assert err.value.path == "formation.d_leader_follower_m"
    assert scn.load(overrides={**tight, "formation.kind": "wedge"}).formation.kind == "wedge"


@pytest.mark.parametrize("name", ["paper.toml", "attitude-bound.toml", "swap.toml", "pillar.toml"])
def test_the_effective_scenario_printed_as_toml_loads_back_equal(name: str, tmp_path: Path) -> None:
    """``formation scenario`` writes every key, defaults filled in; the file loads back to
    the same scenario (obstacles and formation changes, arrays of tables, included)."""
    from common.scenario_cli import scenario_toml

    s = scn.load(scn.DEFAULT_SCENARIO.parent / name)
    path = tmp_path / "effective.toml"
    path.write_text(scenario_toml(s))
    assert scn.load(path) == s
