"""Queries rate-limited per source, in Zenoh, before our code.

A session allowed to ask (any viewer asks ``scenario``, an agent asks ``plans/<other>``)
could ask a thousand times a second; each query answered is a Python callback, a reply
and its bytes on the answering process's cores, which a real-time flight shares.  Zenoh's
downsampling, on ingress and on ``query`` messages only, keeps at most one query per
interval per link and per rule and drops the rest in its own thread: a link is one remote
session (a peer in the mesh, a client at the router), so the limit is per source.

The rates sit far above what a genuine process asks: the scenario once at start (retried
every second while unanswered), a neighbour's held plans once per step it waited a
quarter of a second for them (``agents.run``), so at most 4 a second per neighbour.  One
rule per agent's ``plans/<agent>``, so a follower asking two neighbours in one instant
loses neither.  Pushes are never downsampled: a genuine message dropped by a limit costs a
control loop more than a flood does (docs/security.md, "Floods").

Applied by every peer and router (their links are the sources); never in a client, whose
one link is its router's, carrying every source's queries.
"""

from __future__ import annotations

from typing import Any

SCENARIO_QUERIES_HZ = 10.0
"""Scenario queries admitted per second per source (a genuine process asks once, retrying each second)."""
PLAN_QUERIES_HZ = 20.0
"""``plans/<agent>`` queries admitted per second per source and agent (a genuine one asks at most 4)."""


def query_limits(agents: tuple[str, ...]) -> list[dict[str, Any]]:
    """Zenoh's ``downsampling`` config: the ingress query limits of a deployment of ``agents``."""
    rules = [{"key_expr": "formation/*/scenario", "freq": SCENARIO_QUERIES_HZ}]
    rules += [{"key_expr": f"formation/*/plans/{agent}", "freq": PLAN_QUERIES_HZ} for agent in agents]
    return [{"id": "queries", "flows": ["ingress"], "messages": ["query"], "rules": rules}]
