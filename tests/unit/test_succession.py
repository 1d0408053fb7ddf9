"""The leadership rule (common/succession.py) on the partition cases, as each side sees them."""

from __future__ import annotations

import pytest

from common.succession import Claim, better, next_claim, quorum, stands, successor

THREE = ("leader", "f1", "f2")
FOUR = ("leader", "f1", "f2", "f3")
FIRST = Claim(0, "leader")


def test_successor_is_the_next_live_agent_in_order_cyclically() -> None:
    assert successor(THREE, "leader", {"f1", "f2"}) == "f1"
    assert successor(THREE, "leader", {"f2"}) == "f2"
    assert successor(THREE, "f2", {"leader", "f1"}) == "leader"
    assert successor(THREE, "leader", set()) is None


@pytest.mark.parametrize(("alive", "expected"), [(2, True), (1, False)])
def test_a_quorum_is_more_than_half_of_the_agents(alive: int, expected: bool) -> None:
    assert quorum(THREE, THREE[:alive]) is expected
    assert quorum(FOUR, FOUR[: 2 * alive]) is (2 * alive > 2)


def test_a_follower_cut_off_alone_claims_nothing_and_the_heal_changes_nothing() -> None:
    # f2's side of the cut: the leader and f1 have gone
    assert next_claim(FIRST, THREE, {"f2"}) is None
    # the majority's side never lost its leader; on the heal f2 sees the claim it holds
    assert stands(FIRST, FIRST, THREE, set(THREE))


def test_a_leader_cut_off_is_replaced_by_the_majority_and_steps_down_on_the_heal() -> None:
    # f1's and f2's side: the leader has gone, they are two of three
    after = next_claim(FIRST, THREE, {"f1", "f2"})
    assert after == Claim(1, "f1")
    assert next_claim(FIRST, THREE, {"f2", "f1"}) == after  # both compute the same claim
    # the old leader's side: it saw the others go, but only a leader's departure moves the
    # lead, so it still holds term 0; on the heal it takes f1's term 1 (and withdraws)
    assert stands(after, FIRST, THREE, {"f1", "f2"})
    assert better(after, FIRST, THREE)
    # the majority does not take the returning leader's older claim
    assert not stands(FIRST, after, THREE, {"leader", "f2"})


def test_a_two_two_split_at_four_agents_gives_the_leaderless_half_no_leader() -> None:
    assert next_claim(FIRST, FOUR, {"f2", "f3"}) is None  # two of four is no quorum
    assert next_claim(FIRST, FOUR, {"f1", "f2", "f3"}) == Claim(1, "f1")  # three of four is


def test_two_claims_of_one_term_are_settled_by_succession_order() -> None:
    f1, f2 = Claim(1, "f1"), Claim(1, "f2")
    assert stands(f1, f2, THREE, set(THREE)) and not stands(f2, f1, THREE, set(THREE))


def test_a_claim_without_a_vacancy_stands_for_nobody() -> None:
    everyone = set(THREE)
    assert not stands(Claim(1, "f2"), FIRST, THREE, everyone)  # f1 is next, not f2
    assert not stands(Claim(10**6, "f2"), FIRST, THREE, everyone)  # a huge term changes nothing
    assert not stands(Claim(1, "f2"), FIRST, THREE, {"f1", "f2"})  # the leader gone: still f1's
    assert not stands(Claim(0, "f2"), FIRST, THREE, everyone)  # same term, later in order


def test_an_agent_back_after_several_handovers_takes_the_current_claim() -> None:
    # it left under the leader (term 0); since then the leader and f1 have gone and f2 leads
    assert stands(Claim(2, "f2"), FIRST, THREE, {"f2"})
