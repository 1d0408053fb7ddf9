"""The leadership rule (runtime/succession.py) on the partition cases, as each side sees them."""

from __future__ import annotations

import pytest

from runtime.succession import (
    Claim,
    Vote,
    admissible,
    best_admissible,
    better,
    next_claim,
    quorum,
    stands,
    successor,
)

THREE = ("leader", "f1", "f2")
FOUR = ("leader", "f1", "f2", "f3")
FIRST = Claim(0, "leader")


def votes(term: int, *agents: str) -> set[Vote]:
    return {Vote(term, a) for a in agents}


LOST_LEADER = votes(0, "f1", "f2")  # the majority saw the term-0 leader go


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
    assert stands(FIRST, FIRST, THREE, set(THREE), votes(0, "f2"))  # f2's vote alone is no vacancy


def test_a_leader_cut_off_is_replaced_by_the_majority_and_steps_down_on_the_heal() -> None:
    # f1's and f2's side: the leader has gone, they are two of three
    after = next_claim(FIRST, THREE, {"f1", "f2"})
    assert after == Claim(1, "f1")
    assert next_claim(FIRST, THREE, {"f2", "f1"}) == after  # both compute the same claim
    # the old leader's side: it saw the others go, but only a leader's departure moves the
    # lead, so it still holds term 0; on the heal it takes f1's term 1 (and withdraws)
    assert stands(after, FIRST, THREE, {"f1", "f2"}, LOST_LEADER)
    assert better(after, FIRST, THREE)
    # the majority does not take the returning leader's older claim
    assert not stands(FIRST, after, THREE, {"leader", "f2"}, LOST_LEADER)


def test_a_two_two_split_at_four_agents_gives_the_leaderless_half_no_leader() -> None:
    assert next_claim(FIRST, FOUR, {"f2", "f3"}) is None  # two of four is no quorum
    assert next_claim(FIRST, FOUR, {"f1", "f2", "f3"}) == Claim(1, "f1")  # three of four is


def test_two_claims_of_one_term_are_settled_by_succession_order() -> None:
    f1, f2 = Claim(1, "f1"), Claim(1, "f2")
    assert stands(f1, f2, THREE, set(THREE), LOST_LEADER)
    assert not stands(f2, f1, THREE, set(THREE), LOST_LEADER)


def test_a_claim_without_a_vacancy_stands_for_nobody() -> None:
    everyone = set(THREE)
    assert not stands(Claim(1, "f2"), FIRST, THREE, everyone, LOST_LEADER)  # f1 is next, not f2
    assert not stands(Claim(10**6, "f2"), FIRST, THREE, everyone, set())  # a huge term changes nothing
    assert not stands(Claim(1, "f2"), FIRST, THREE, {"f1", "f2"}, LOST_LEADER)  # still f1's
    assert not stands(Claim(0, "f2"), FIRST, THREE, everyone, set())  # same term, later in order


@pytest.mark.parametrize("term", [1, 2, 7, 10**6])
def test_the_successor_cannot_take_the_lead_from_a_live_leader(term: int) -> None:
    """Pre-vote: f1 is the successor, but only its own vote says the leader is gone."""
    own = votes(term - 1, "f1")
    assert not stands(Claim(term, "f1"), FIRST, THREE, set(THREE), own)
    assert not admissible(Claim(term, "f1"), THREE, own)
    # with the majority's votes for the term before it, the same claim stands
    assert stands(Claim(1, "f1"), FIRST, THREE, set(THREE), LOST_LEADER)


def test_votes_count_per_term_and_per_agent() -> None:
    assert not admissible(Claim(2, "f2"), THREE, LOST_LEADER)  # votes for term 0 make term 1, not 2
    assert admissible(Claim(2, "f2"), THREE, votes(1, "leader", "f2"))
    assert not admissible(Claim(1, "f1"), FOUR, votes(0, "f1", "f2"))  # two of four is no quorum
    assert admissible(Claim(1, "f1"), FOUR, votes(0, "f1", "f2", "f3"))


def test_a_forged_claim_in_the_history_before_the_start_is_taken_by_nobody() -> None:
    """Joining views take the best admissible claim: a term-0 claim by anyone but the first
    in order, or a later term without a quorum's votes, never."""
    forged = {Claim(0, "f2"), Claim(1, "f2"), Claim(999999999, "f1")}
    assert best_admissible(forged, THREE, votes(0, "f2")) is None
    assert best_admissible({*forged, FIRST}, THREE, votes(0, "f2")) == FIRST
    # a genuine handover's claim, with its votes still live, is taken by a joining view
    assert best_admissible({*forged, Claim(1, "f1")}, THREE, LOST_LEADER) == Claim(1, "f1")


def test_an_agent_back_after_several_handovers_takes_the_current_claim() -> None:
    # it left under the leader (term 0); since then the leader and f1 have gone and f2 leads
    assert stands(Claim(2, "f2"), FIRST, THREE, {"f2"}, votes(1, "leader", "f2"))


@pytest.mark.parametrize("term", ["²", "1²", "", "-1", "+1", "1 ", "0x1", "1234567890", "١"])
def test_a_token_key_is_a_claim_or_a_vote_only_with_ascii_digits(term: str) -> None:
    from runtime.bus import Keys

    keys = Keys("r")
    assert keys.claim_of(f"formation/r/leader/f2/{term}") is None
    assert keys.vote_of(f"formation/r/vote/f2/{term}") is None


def test_token_keys_round_trip() -> None:
    from runtime.bus import Keys

    keys = Keys("r")
    assert keys.claim_of(keys.leader(Claim(7, "f1"))) == Claim(7, "f1")
    assert keys.vote_of(keys.vote(Vote(3, "f2"))) == Vote(3, "f2")
    assert keys.claim_of("formation/r/leader//1") is None


def test_a_throttled_warning_is_written_once_an_interval_with_the_count_held_back() -> None:
    from runtime.throttle import LogThrottle

    now = [0.0]
    throttle = LogThrottle(5.0, clock=lambda: now[0])
    written = []
    for i in range(3000):
        now[0] = i * 0.01  # 3000 in 30 s
        held = throttle.due("f2")
        if held is not None:
            written.append(held)
    # at 0, 5, ... 25 s; each after the first tells the 499 held back since the one before
    assert written == [0, 499, 499, 499, 499, 499]
    assert throttle.due("f1") == 0  # another source has its own interval


def test_a_claim_ignored_is_counted_once_in_the_flight_even_when_its_token_comes_back() -> None:
    """A session that reconnects declares its tokens again (seen under load: an attacker's
    3000 claims counted 6000 times); the book still ignores each claim once."""
    from runtime.succession import Claim, ClaimBook

    book = ClaimBook(("leader", "f1", "f2"))
    claim = Claim(4, "f2")
    assert book.claim_changed(claim, True) and book.ignore(claim)
    assert not book.ignore(claim)
    book.claim_changed(claim, False)
    assert book.claim_changed(claim, True)
    assert not book.ignore(claim)
    assert claim in book.live
