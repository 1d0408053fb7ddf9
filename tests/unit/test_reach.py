"""Which other agents an agent follows (agents/reach.py): those its relative sensor reads
near, their plans used from two steps after they came into reach, let go when read far."""

from __future__ import annotations

import numpy as np

from agents.controller import AgentController
from agents.reach import REACH_RELEASE, Reach
from common import scenario as scn
from common.scenario_cli import agent_ids

OTHERS = ("a", "b", "c")
START = {"a": np.array([0.5, 0.0]), "b": np.array([3.0, 0.0]), "c": np.array([10.0, 0.0])}


def test_those_near_at_the_start_are_followed_from_the_start() -> None:
    reach = Reach(OTHERS, 2.0, START, np.zeros(2))
    assert reach.followed() == ("a",) and reach.usable(0) == ("a",)


def test_one_read_within_reach_is_followed_at_once_and_used_two_steps_later() -> None:
    reach = Reach(OTHERS, 2.0, START, np.zeros(2))
    reach.update(5, {"a": 0.5, "b": 1.9})
    assert reach.followed() == ("a", "b")
    assert reach.usable(5) == reach.usable(6) == ("a",)
    assert reach.usable(7) == ("a", "b")


def test_one_is_let_go_only_beyond_the_release_margin_or_unread() -> None:
    reach = Reach(OTHERS, 2.0, START, np.zeros(2))
    reach.update(1, {"a": 2.0 * REACH_RELEASE - 0.01})
    assert reach.followed() == ("a",)
    reach.update(2, {"a": 2.0 * REACH_RELEASE + 0.01})
    assert reach.followed() == ()
    reach.update(3, {"a": 1.0})
    reach.update(4, {})
    assert reach.followed() == ()


def test_no_reach_follows_every_other_always() -> None:
    reach = Reach(OTHERS, 0.0, START, np.zeros(2))
    reach.update(3, {})
    assert reach.followed() == OTHERS and reach.usable(0) == OTHERS


def test_a_wedge_follower_follows_its_neighbours_and_those_near_not_the_whole_swarm() -> None:
    s = scn.load(overrides={"agents.ids": agent_ids(20), "formation.kind": "wedge"})
    f7 = AgentController(s, "f7")
    assert set(f7.neighbours) <= set(f7.plan_sources)
    assert len(f7.plan_sources) < 19
    every = AgentController(
        scn.load(overrides={"agents.ids": agent_ids(20), "formation.kind": "wedge", "safety.reach_m": 0.0}),
        "f7",
    )
    assert len(every.plan_sources) == 19
