"""Access control by role, default deny: who may put, declare and read which keys.

Zenoh's ``access_control`` filters every message on every link by the remote end's
certificate common name (its identity, runtime/pki.py).  The rules are generated here from
the deployment's identities (``formation pki`` writes them to ``acl.json`` beside the
certificates, so every process and the router load the same rules, never hand-copied):

- plant: puts ``measurement/*``, ``truth/*``, ``event``; serves and answers ``scenario`` and
  ``history/truth/*``, ``history/measurement/*`` (what it put, runtime/history.py);
  token ``alive/plant``; is sent ``control/*``.
- agent X: puts ``plan/X``, ``control/X``, ``estimate/X``; tokens ``alive/X``, ``leader/X/<term>``,
  ``vote/X/<term>`` (its vacancy votes, runtime/succession.py);
  asks ``scenario`` and ``plans/*``; serves and answers ``plans/X`` (the plans it holds) and
  ``history/*/X`` (what it put); is sent
  ``measurement/X``, ``plan/*``, ``event``.
- logger: puts ``metrics``; token ``alive/logger``; asks ``scenario`` and ``history/**``; is
  sent everything.
- observer: token ``alive/observer``; asks ``scenario``; is sent everything.

A single-session identity (every one but the observer, runtime/pki.py) is matched by its
certificate's common name *and* its bound Zenoh session id: a second session holding the
same certificate under another id gets nothing, not even a token.

Everyone may declare subscribers and liveliness subscribers and query liveliness (what
they are then *sent* is the right column).  Keys are ``formation/*/...``: any run name.
Behind a router (``--mode client``) a process's only link is to the router, which
enforces these rules per client; the clients trust the router's link.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from common import names

ALL = "formation/*/**"
_DECLARE_ANY = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
_EGRESS_ANY = [
    "declare_subscriber",
    "declare_liveliness_subscriber",
    "liveliness_token",
    "liveliness_query",
    "declare_queryable",
    "query",
    "reply",
]


def _keys(*suffixes: str) -> list[str]:
    return [f"formation/*/{s}" for s in suffixes]


def _may_put(identity: str, agents: tuple[str, ...]) -> list[str]:
    if identity == names.PLANT:
        return _keys("measurement/*", "truth/*", "event")
    if identity in agents:
        return _keys(f"plan/{identity}", f"control/{identity}", f"estimate/{identity}")
    if identity == names.LOGGER:
        return _keys("metrics")
    return []


def _may_read(identity: str, agents: tuple[str, ...]) -> list[str]:
    if identity == names.PLANT:
        return _keys("control/*")
    if identity in agents:
        return _keys(f"measurement/{identity}", "plan/*", "event")
    return [ALL]  # logger and observer read everything of the run


def _tokens(identity: str, agents: tuple[str, ...]) -> list[str]:
    own = _keys(f"alive/{identity}")
    return own + (_keys(f"leader/{identity}/*", f"vote/{identity}/*") if identity in agents else [])


def _subject(identity: str, session_ids: Mapping[str, str]) -> dict[str, Any]:
    subject: dict[str, Any] = {"id": identity, "cert_common_names": [identity]}
    if identity in session_ids:
        subject["zids"] = [session_ids[identity]]
    return subject


def access_control(
    agents: tuple[str, ...], *, behind_router: bool = False, session_ids: Mapping[str, str] | None = None
) -> dict[str, Any]:
    """Zenoh's ``access_control`` config (default deny) for a deployment of ``agents``;
    ``behind_router``: a client's, trusting only its router's link; ``session_ids``: the
    bound Zenoh id of each identity that has one (Credentials.session_ids)."""
    session_ids = dict(session_ids or {})
    if behind_router:
        rule = {"id": "router", "messages": ["put", *_EGRESS_ANY], "flows": ["ingress", "egress"]}
        rule |= {"permission": "allow", "key_exprs": [ALL]}
        subject = _subject(names.ROUTER, session_ids) | {"id": "router"}
        policy = {"rules": ["router"], "subjects": ["router"]}
        return {
            "enabled": True,
            "default_permission": "deny",
            "rules": [rule],
            "subjects": [subject],
            "policies": [policy],
        }
    identities = (names.PLANT, names.LOGGER, names.OBSERVER, *agents)
    rules: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def rule(rule_id: str, messages: list[str], flow: str, keys: list[str]) -> str | None:
        """Add an allow rule; None (no rule) when there are no keys to allow."""
        if not keys:
            return None
        rules.append(
            {"id": rule_id, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": keys}
        )
        return rule_id

    for ident in identities:
        ids = [
            rule(f"{ident}:put", ["put"], "ingress", _may_put(ident, agents)),
            rule(f"{ident}:tokens", ["liveliness_token"], "ingress", _tokens(ident, agents)),
            rule(f"{ident}:declare", _DECLARE_ANY, "ingress", [ALL]),
            rule(f"{ident}:read", ["put"], "egress", _may_read(ident, agents)),
            rule(f"{ident}:egress", _EGRESS_ANY, "egress", [ALL]),
        ]
        if ident == names.PLANT:
            ids.append(
                rule(
                    f"{ident}:scenario",
                    ["declare_queryable", "reply"],
                    "ingress",
                    _keys("scenario", "history/truth/*", "history/measurement/*"),
                )
            )
        else:
            asks = _keys("scenario", *(("plans/*",) if ident in agents else ()))
            asks += _keys("history/**") if ident == names.LOGGER else []  # what it missed
            ids.append(rule(f"{ident}:ask", ["query"], "ingress", asks))
        if ident in agents:  # its own plans, asked for again by a neighbour that lost one
            ids.append(
                rule(
                    f"{ident}:plans",
                    ["declare_queryable", "reply"],
                    "ingress",
                    _keys(f"plans/{ident}", f"history/*/{ident}"),
                )
            )
        policies.append({"rules": [r for r in ids if r is not None], "subjects": [ident]})
    subjects = [_subject(ident, session_ids) for ident in identities]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
