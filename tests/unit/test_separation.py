"""Separation: the half-planes' geometry, the rows in every solve method, the metric."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agents import separation
from agents.controller import AgentController
from agents.faults import PlanLie
from common import scenario as scn
from common.model import POSITION
from common.plan import aged, prior_plan
from mission.closed_loop import closed_loop_metrics, run_closed_loop
from recorder.metrics import pair_min_separation, separation_figures

SAFETY = scn.SafetySpec(separation_m=0.3, confidence_sigmas=2.0, activation_m=0.5, rotation_rad=0.0)
ON = {"safety.separation_m": 0.3}
"""The paper's mission with the separation on (paper.toml leaves it off)."""
TURNED = scn.SafetySpec(separation_m=0.3, confidence_sigmas=2.0, activation_m=0.5, rotation_rad=0.35)


@pytest.mark.parametrize("safety", [SAFETY, TURNED])
def test_every_position_a_half_plane_admits_keeps_the_tightened_radius(safety: scn.SafetySpec) -> None:
    rng = np.random.default_rng(0)
    own = rng.uniform(-1, 1, (30, 2))
    others = own[None] + rng.normal(0, 0.3, (2, 30, 2))
    sigma_other, sigma_own = np.array([0.05, 0.0]), 0.04
    hp = separation.half_planes(own, others, sigma_other, sigma_own, safety)
    if safety.rotation_rad:  # turned counter-clockwise from the line between the agents
        rel = own[None] - others
        cross = rel[..., 0] * hp.normals[..., 1] - rel[..., 1] * hp.normals[..., 0]
        posed = np.any(hp.normals != 0, axis=-1)
        assert np.all(cross[posed] > 0)
    radius = 0.3 + 2.0 * np.sqrt(sigma_own**2 + sigma_other**2)
    posed = np.any(hp.normals != 0, axis=-1)
    np.testing.assert_allclose(np.linalg.norm(hp.normals[posed], axis=-1), 1.0)
    # a posed row: every p with n.p >= b is at least r from q (the half-plane is tangent)
    for j, k in zip(*np.nonzero(posed), strict=True):
        n, q = hp.normals[j, k], others[j, k]
        p = q + radius[j] * n + 5.0 * rng.normal(size=2)
        if n @ p >= hp.bounds[j, k]:
            assert np.linalg.norm(p - q) >= radius[j] - 1e-12
        assert np.linalg.norm(q + radius[j] * n - q) == pytest.approx(radius[j])
    # a row is posed exactly where the linearisation point comes within r + activation
    dist = np.linalg.norm(own[None] - others, axis=-1)
    np.testing.assert_array_equal(posed, dist <= radius[:, None] + 0.5)
    assert np.all(hp.bounds[~posed] == separation.INACTIVE_BOUND_M)


def test_coincident_points_separate_along_z_and_sigma_grows_with_age() -> None:
    hp = separation.half_planes(np.zeros((1, 2)), np.zeros((1, 1, 2)), np.zeros(1), 0.0, SAFETY)
    np.testing.assert_array_equal(hp.normals[0, 0], [0.0, 1.0])
    assert hp.bounds[0, 0] == pytest.approx(0.3)
    assert separation.aged_sigma(0.05, 2, 0.05, SAFETY) == pytest.approx(0.05 + 0.2 * 0.1)
    assert separation.aged_sigma(0.05, 100, 0.05, SAFETY) == pytest.approx(0.2)  # capped
    assert separation.aged_sigma(0.05, -1, 0.05, SAFETY) == 0.05
    assert separation.position_sigma(np.array([0.01, 9, 0.04, 9, 9, 9])) == pytest.approx(0.2)


def test_min_separation_is_over_every_pair_and_skips_missing_truth() -> None:
    pos = {
        "a": np.array([[0.0, 0.0], [0.0, 0.0]]),
        "b": np.array([[3.0, 4.0], [0.0, 1.0]]),
        "c": np.array([[np.nan, np.nan], [0.0, -0.25]]),
    }
    assert pair_min_separation(pos) == {"a-b": 1.0, "a-c": 0.25, "b-c": 1.25}
    assert separation_figures(pos)["min_separation_m"] == 0.25


def _blocked_problem(method: str, agent: str):
    """``agent``'s OCP (its role's ``method``) at step 0 with another agent parked 0.1 m off
    the course its reference leads it along (posed as that agent's plan): the OCP, its
    solve arguments and the half-planes."""
    # the optimum is tested, not the tick: a loaded machine took 0.53 s over this first
    # (cold) solve of a process, past the flight's cap of 0.5 s, and flew the fail-safe
    sc = scn.load(overrides={"noise.kind": "none", "solver.max_wall_time_s": 30.0, **ON})
    role = "leader_method" if agent == sc.leader else "follower_method"
    sc = dataclasses.replace(sc, solver=dataclasses.replace(sc.solver, **{role: method}))
    ctl = AgentController(sc, agent)
    n = sc.time.horizon_steps
    x0 = sc.initial_states()
    lead = sc.leader
    t = np.arange(n + 1) * sc.time.dt_s
    reference = sc.reference.trajectory().state(t)
    if agent != lead:
        reference[:, list(POSITION)] += ctl.role.offset
    own = reference[1:, list(POSITION)]
    parked = np.tile(own[n // 2] + [0.0, 0.1], (1, n, 1))
    hp = separation.half_planes(
        own, np.repeat(parked, ctl.ocp.shape.n_others, axis=0), np.zeros(2), 0.0, SAFETY
    )
    nbr = (
        np.stack([np.tile(x0[j][list(POSITION)], (n + 1, 1)) for j in ctl.neighbours])
        if ctl.neighbours
        else None
    )
    return ctl.ocp, x0[agent], reference, nbr, hp, parked[0]


@pytest.mark.parametrize(
    ("agent", "method"), [("leader", "ipopt"), ("leader", "daqp"), ("f1", "ipopt"), ("f1", "gn")]
)
def test_every_method_keeps_the_separation_and_gives_ipopts_optimum(agent: str, method: str) -> None:
    ocp, x0, reference, nbr, hp, parked = _blocked_problem(method, agent)
    assert ocp.method == method and hp.active_rows > 0
    got = ocp.solve(x0, reference, nbr, separation=hp)
    assert got.success, got.status
    assert ocp.fast_failures == 0
    planned = got.states[1:, list(POSITION)]
    posed = np.any(hp.normals[0] != 0, axis=-1)
    # the plan keeps the separation wherever it is posed (the slack is not used: feasible)
    assert np.min(np.linalg.norm(planned[posed] - parked[posed], axis=-1)) >= 0.3 - 1e-6
    free_ocp, *_ = _blocked_problem(method, agent)
    free = free_ocp.solve(x0, reference, nbr)
    assert np.min(np.linalg.norm(free.states[1:, list(POSITION)] - parked, axis=-1)) < 0.3  # it binds
    if method != "ipopt":
        # within each method's documented accuracy (tests/unit/test_fast_paths.py): DAQP's
        # optimum to 1e-6 of the bounds; Gauss-Newton stops on its predicted step, 1e-3
        ref_ocp, *_ = _blocked_problem("ipopt", agent)
        expected = ref_ocp.solve(x0, reference, nbr, separation=hp)
        scale = ocp.params.input_bounds
        within = 1e-4 if method == "daqp" else 1e-3
        assert np.max(np.abs((got.inputs - expected.inputs) / scale)) < within


def _lie(scenario: scn.Scenario, liar: str) -> PlanLie:
    """``liar``'s plans told 0.6 m low, eased in over 2 s from t = 2 s, while it flies its
    own slot honestly."""
    return PlanLie(-0.6, 2.0, 2.0, scenario.time.dt_s, liar)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_neighbour_that_lies_about_its_plan_is_caught_and_kept_clear_of(seed: int) -> None:
    """f2 broadcasts plans 0.6 m low while it flies its slot: f1 checks them against its
    relative sensor, marks f2 suspect within 1 s of the lie leaving the gate, keeps >= 0.25 m
    from it and holds its formation (RMSE <= 0.1 m); the leader finds it suspect too."""
    sc = scn.load(overrides={"seed": seed, **ON})
    lie = _lie(sc, "f2")
    result = run_closed_loop(sc, broadcast=lie.told)
    doc = closed_loop_metrics(sc, result, "liar")
    assert doc["pair_min_separation_m"]["f1-f2"] >= 0.25
    assert doc["formation_rmse_m"]["f1"] <= 0.1
    assert set(result.suspects["f1"]) == {"f2"} and set(result.suspects["leader"]) == {"f2"}
    assert result.suspects["f2"] == {}
    # the lie leaves the gate once it is larger than the gate's radius for f1's check
    sensor = sc.relative_sensor()
    gate = -2.0 * np.log(1.0 - sc.safety.gate_probability)
    radius = np.sqrt(gate * (sensor.sigma[0] ** 2 + 2 * 0.0424**2))
    dt = sc.time.dt_s
    out_of_gate = next(k for k in range(sc.time.steps) if abs(lie.size_m(k)) > radius)
    assert (result.suspects["f1"]["f2"] - out_of_gate) * dt <= 1.0


@pytest.mark.parametrize("noise", ["none", "process", "localisation", "both"])
def test_no_honest_agent_is_ever_suspect(noise: str) -> None:
    sc = scn.load(overrides={"noise.kind": noise, "seed": 5, **ON})
    result = run_closed_loop(sc)
    assert all(found == {} for found in result.suspects.values()), result.suspects


def test_the_swap_scenario_crosses_without_a_collision() -> None:
    """f1 and f2 swap slots at 4 s, so straight paths cross: without the constraint they
    come within centimetres; with it, they keep the separation."""
    swap = scn.DEFAULT_SCENARIO.parent / "swap.toml"
    sc = scn.load(swap, overrides={"seed": 0})
    assert (
        sc.formation_geometry(None, 3.9).offset("f1")[1]
        > 0
        > sc.formation_geometry(None, 4.0).offset("f1")[1]
    )
    kept = closed_loop_metrics(sc, run_closed_loop(sc), "swap")
    assert kept["min_separation_m"] >= 0.3, kept["pair_min_separation_m"]
    free = scn.load(swap, overrides={"seed": 0, "safety.separation_m": 0.0})
    crossed = closed_loop_metrics(free, run_closed_loop(free), "swap-free")
    assert crossed["pair_min_separation_m"]["f1-f2"] < 0.15


@pytest.mark.parametrize("separation_m", [0.0, 0.6])
def test_the_centralised_baseline_keeps_every_pair_apart(separation_m: float) -> None:
    """Asked for 0.6 m between every pair, more than the triangle's 0.5 m sides, the joint
    plan spreads the swarm: from its second half on every pair keeps 0.6 m (the rows the
    dynamics cannot meet so soon relax alone); without it the sides stay near 0.5 m."""
    from agents.centralised import CentralisedOCP

    sc = scn.load(overrides={"noise.kind": "none", "safety.separation_m": separation_m})
    joint = CentralisedOCP(sc).solve(0, sc.initial_states())
    assert joint.success, joint.status
    half = sc.time.horizon_steps // 2
    pos = {a: s[half:, list(POSITION)] for a, s in joint.states.items()}
    closest = min(pair_min_separation(pos).values())
    if separation_m:
        assert closest >= 0.6 - 1e-6
    else:
        assert closest < 0.55


def test_every_agent_keeps_clear_of_the_pillar() -> None:
    """scenarios/pillar.toml: a 0.15 m disc on the reference path; no agent comes closer
    to its edge than 0.15 m (the leader flies round it, its tracking the worse for it)."""
    sc = scn.load(scn.DEFAULT_SCENARIO.parent / "pillar.toml", overrides={"seed": 0})
    doc = closed_loop_metrics(sc, run_closed_loop(sc), "pillar")
    assert set(doc["obstacle_clearance_m"]) == set(sc.agents.ids)
    assert min(doc["obstacle_clearance_m"].values()) >= 0.15, doc["obstacle_clearance_m"]
    free = dataclasses.replace(sc, safety=dataclasses.replace(sc.safety, obstacle_clearance_m=0.0))
    assert separation.obstacle_half_planes(np.zeros((3, 2)), 0.0, free.safety, 0.0).bounds.shape == (1, 3)


def test_a_silent_neighbours_plan_is_no_track_for_the_distance_term() -> None:
    """A neighbour whose plan is more than STALE_STEPS older than the Jacobi scheme's k-1
    is silent: its plan, extended under hover past its end, is a ghost (the plant holds the
    vehicle, common/hold.py), so without a sensed track its distance term is left out."""
    sc = scn.load()
    ctl = AgentController(sc, "f1")
    x0 = sc.initial_states()
    ctl.observe(0, sc.sensor_model().C @ x0["f1"])
    k = 20
    fresh = {a: prior_plan(a, k - 1, x0[a], ctl.model, sc.time.horizon_steps) for a in ctl.plan_sources}
    nbr, weights = ctl.neighbour_tracks(k, fresh)
    assert weights.tolist() == [1.0, 1.0]
    i = list(ctl.neighbours).index("f2")
    np.testing.assert_allclose(nbr[i], aged(fresh["f2"], k, ctl.model)[:, list(POSITION)])
    old = k - 2 - separation.STALE_STEPS
    for age, kept in ((k - 1 - separation.STALE_STEPS, 1.0), (old, 0.0)):
        plans = fresh | {"f2": prior_plan("f2", age, x0["f2"], ctl.model, sc.time.horizon_steps)}
        nbr, weights = ctl.neighbour_tracks(k, plans)
        assert weights[i] == kept, age
        assert weights[1 - i] == 1.0


def test_an_agent_is_silent_once_its_newest_plan_is_stale_steps_older_than_k_minus_1() -> None:
    k = 50
    assert not separation.is_silent(k - 1, k)  # the Jacobi scheme's own
    assert not separation.is_silent(k - 1 - separation.STALE_STEPS, k)
    assert separation.is_silent(k - 2 - separation.STALE_STEPS, k)


def test_a_given_radius_replaces_the_tightened_separation_for_its_agent_only() -> None:
    """Right of way's rows: the other agent given a radius is kept at exactly that, the
    rest at the separation tightened by their uncertainty."""
    n = 4
    own = np.column_stack([np.linspace(0.0, 0.3, n), np.zeros(n)])
    others = np.stack([own + [0.2, 0.0], own + [0.0, 0.2]])  # both inside the activation band
    sigma = np.array([0.05, 0.05])
    given = separation.half_planes(own, others, sigma, 0.0, SAFETY, radius_m=np.array([0.15, np.inf]))
    full = separation.half_planes(own, others, sigma, 0.0, SAFETY)
    inner = separation.half_planes(
        own, others, sigma, 0.0, dataclasses.replace(SAFETY, separation_m=0.15), confidence_sigmas=0.0
    )
    np.testing.assert_allclose(given.bounds[0], inner.bounds[0])
    np.testing.assert_allclose(given.bounds[1], full.bounds[1])
    assert np.all(given.bounds[0] < full.bounds[0])  # the higher one keeps less


def test_priority_is_the_current_leader_first_then_the_succession_order() -> None:
    s = scn.load(overrides={"safety.right_of_way": True, "safety.priority": "succession"})
    leader, f1, f2 = (AgentController(s, a) for a in ("leader", "f1", "f2"))
    assert leader._outranks("f1") and leader._outranks("f2") and f1._outranks("f2")
    assert not f1._outranks("leader") and not f2._outranks("f1")
    f2.set_leader("f2")  # after a handover the new leader has priority over everyone
    assert f2._outranks("leader") and f2._outranks("f1")


def test_by_default_only_the_leader_has_priority_and_the_followers_are_alike() -> None:
    s = scn.load()
    assert s.safety.right_of_way and s.safety.priority == "leader"
    leader, f1, f2 = (AgentController(s, a) for a in ("leader", "f1", "f2"))
    assert leader._outranks("f1") and leader._outranks("f2")
    assert not f1._outranks("f2") and not f2._outranks("f1") and not f1._outranks("leader")
    f1.set_leader("f1")  # the new leader has priority over everyone
    assert f1._outranks("leader") and f1._outranks("f2")


def test_an_inner_distance_beyond_the_separation_is_refused_naming_the_field() -> None:
    with pytest.raises(scn.ScenarioError, match=r"safety\.inner_m"):
        scn.load(overrides={"safety.right_of_way": True, "safety.inner_m": 0.5})


def test_the_nearest_others_are_kept_in_their_order_and_the_rest_counted() -> None:
    """Of five others, three posed (two far off, no row): a budget of two keeps the two
    nearest posed, in their order among the five, and counts the third; a budget of five or
    more keeps the rows as they are."""
    n = 4
    own = np.zeros((n, 2))
    dist = np.array([0.6, 3.0, 0.4, 0.5, 4.0])  # m; separation 0.3 + activation 0.5 poses 0, 2, 3
    others = np.stack([np.tile([0.0, d], (n, 1)) for d in dist])
    spec = scn.SafetySpec(confidence_sigmas=0.0)
    planes = separation.half_planes(own, others, np.zeros(5), 0.0, spec)
    posed = np.any(planes.normals != 0.0, axis=(1, 2))
    assert posed.tolist() == [True, False, True, True, False]
    kept = separation.nearest(planes, own, others, 2)
    assert kept.kept.tolist() == [2, 3]
    assert kept.dropped == 1 and kept.nearest_dropped_m == pytest.approx(0.6)
    np.testing.assert_array_equal(kept.planes.bounds, planes.bounds[[2, 3]])
    padded = separation.nearest(planes, own, others, 4)
    assert padded.kept.tolist() == [0, 2, 3] and padded.dropped == 0
    assert padded.planes.bounds.shape == (4, n) and np.all(padded.planes.normals[3] == 0.0)
    whole = separation.nearest(planes, own, others, 5)
    assert whole.planes is planes and whole.dropped == 0
