"""Least privilege from the process graph: each user's rights on a router, as a zenoh ACL.

A user is a node of the graph (its certificate's common name is the node's name). Seen from the
router, it may only:

- put what it produces (publishes, events, the `shared` keys it is listed in), and be told of
  the subscribers of those keys;
- declare subscribers on what it subscribes to, and receive those samples;
- declare queryables on what it answers, plus its stats (`kinbot/<robot>/<name>/stats`), receive
  those queries and reply on them;
- query what it queries, be told of those queryables and receive their replies;
- hold its health token (`kinbot/<robot>/health/<name>`), and watch the tokens it `watches`.

People (`operator`) are the external node: they get exactly what the graph declares for it.

A fleet (`robots`, more than one): a `per: robot` node's instance for robot R is the user
`<node>@R`, with that robot's keys only (r2's navigator cannot drive r1), and its `{peer}` keys
for each other robot (reading the other robots' poses); a site node's rights cover every
robot's keys, its stats and health token on the first robot's.
The other router (the link) gets what crosses it: in, what the other machine's users may send;
out, what this machine's users may send. A split fleet's offboard router has one link per robot
router, each holding that robot's keys (and the site's) only. Everything else is denied
(`default_permission: deny`).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import zenoh

from services.launch.graph import Node, fill, load_graph, peers

INGRESS, EGRESS = "ingress", "egress"
Grant = tuple[str, str]  # (message, flow)
Rights = dict[Grant, set[str]]  # -> key expressions


def _keys(keys: Iterable[str], values: dict[str, str]) -> set[str]:
    return {f for k in keys for f in fill(k, values)}


def _each(keys: Iterable[str], values: dict[str, str], robots: list[str]) -> set[str]:
    """`keys` for each robot of `robots`; with more than one, {peer} is each's other robots
    (with one, the peers that `values` name)."""
    out: set[str] = set()
    for r in robots:
        v = {**values, "robot": r}
        if len(robots) > 1:
            v["peers"] = peers(robots, r)
        out |= _keys(keys, v)
    return out


def node_rights(
    node: Node,
    shared: dict[str, tuple[str, ...]],
    values: dict[str, str],
    robots: list[str] | None = None,
) -> Rights:
    """What `node` may do on its router, keys filled with `values` ({robot}, {site}); a site
    node serving `robots` gets each robot's keys."""
    rs = robots or [values["robot"]]
    produces = _each(
        [*node.outputs(), *(k for k, ns in shared.items() if node.name in ns)], values, rs
    )
    inputs = _each(node.keys("subscribes"), values, rs)
    answers = _each(node.keys("answers"), values, rs)
    queries = _each(node.keys("queries"), values, rs)
    watches = _each(node.watches, values, rs)
    tokens: set[str] = set()
    asked = set(answers)
    if not node.external:  # every service: its stats queryable and its health token
        answers.add(f"kinbot/{values['robot']}/{node.name}/stats")
        # a query of every service's stats at once (the console's, people's) carries the
        # wildcard, which a rule naming one service's key does not include; the router still
        # forwards it only to the queryables it matches
        asked |= {
            f"kinbot/{values['robot']}/{node.name}/stats",
            f"kinbot/{values['robot']}/*/stats",
        }
        tokens.add(f"kinbot/{values['robot']}/health/{node.name}")
    return {
        ("put", INGRESS): produces,
        ("declare_subscriber", EGRESS): set(produces),
        ("declare_subscriber", INGRESS): inputs,
        ("put", EGRESS): set(inputs),
        ("declare_queryable", INGRESS): answers,
        ("query", EGRESS): asked,
        ("reply", INGRESS): set(answers),
        ("query", INGRESS): queries,
        ("declare_queryable", EGRESS): set(queries),
        ("reply", EGRESS): set(queries),
        ("liveliness_token", INGRESS): tokens,
        ("declare_liveliness_subscriber", INGRESS): watches,
        ("liveliness_query", INGRESS): set(watches),
        ("liveliness_token", EGRESS): set(watches),
    }


def union(rights: Iterable[Rights]) -> Rights:
    out: Rights = {}
    for r in rights:
        for grant, keys in r.items():
            out.setdefault(grant, set()).update(keys)
    return out


def link_rights(this_side: Iterable[Rights], other_side: Iterable[Rights]) -> Rights:
    """The other router's rights on this one: it brings in what the other machine's users send
    their router, and takes out what this machine's users send theirs."""
    out: Rights = {}
    for (message, flow), keys in union(other_side).items():
        if flow == INGRESS:
            out[(message, INGRESS)] = set(keys)
    for (message, flow), keys in union(this_side).items():
        if flow == INGRESS:
            out[(message, EGRESS)] = set(keys)
    return out


def users_rights(
    users: Iterable[str], values: dict[str, str], robots: list[str] | None = None
) -> dict[str, Rights]:
    """Each user's rights; with a fleet of `robots`, a per-robot node is one user per robot
    (`<node>@<robot>`), the first robot's keys holding the site nodes' stats and tokens."""
    nodes, shared = load_graph()
    rs = robots or [values["robot"]]
    out = {}
    for u in users:
        node = nodes[u]
        if node.per == "robot" and len(rs) > 1:
            for r in rs:
                mine = {**values, "robot": r, "peers": peers(rs, r)}
                out[f"{u}@{r}"] = node_rights(node, shared, mine)
        else:
            out[u] = node_rights(node, shared, {**values, "robot": rs[0]}, rs)
    return out


def access_control(
    users: dict[str, Rights],
    link_name: str | None,
    link: Rights | None,
    links: dict[str, Rights] | None = None,
    names: dict[str, list[str]] | None = None,
) -> dict[str, Any]:
    """The `access_control` section of a router's config: one subject per user, its rules
    grouped by flow and key set. `link_name`: the other router's name; `links`: more routers
    (a split fleet's offboard router links to each robot's). A subject's certificate common
    names are its own name, or `names[subject]`."""
    everyone = dict(users)
    if link_name is not None and link is not None:
        everyone[link_name] = link
    everyone |= links or {}
    rules, subjects, policies = [], [], []
    for name, rights in everyone.items():
        groups: dict[tuple[str, tuple[str, ...]], list[str]] = {}
        for (message, flow), keys in sorted(rights.items()):
            if keys:
                groups.setdefault((flow, tuple(sorted(keys))), []).append(message)
        ids = []
        for n, ((flow, key_exprs), messages) in enumerate(sorted(groups.items())):
            ids.append(f"{name}/{n}")
            rules.append(
                {
                    "id": ids[-1],
                    "permission": "allow",
                    "messages": messages,
                    "flows": [flow],
                    "key_exprs": list(key_exprs),
                }
            )
        subjects.append({"id": name, "cert_common_names": (names or {}).get(name, [name])})
        policies.append({"id": name, "rules": ids, "subjects": [name]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def allowed(acl: dict[str, Any], name: str, message: str, flow: str, key: str) -> bool:
    """Does `acl` let the subject with common name `name` do `message` on `key` (`flow`)? As
    zenoh decides: a rule applies when one of its key expressions includes the message's key."""
    subjects = {s["id"] for s in acl["subjects"] if name in s.get("cert_common_names", [])}
    rule_ids = {r for p in acl["policies"] if subjects & set(p["subjects"]) for r in p["rules"]}
    ke = zenoh.KeyExpr(key)
    for rule in acl["rules"]:
        if rule["id"] not in rule_ids or message not in rule["messages"]:
            continue
        if flow in rule["flows"] and any(zenoh.KeyExpr(k).includes(ke) for k in rule["key_exprs"]):
            return rule["permission"] == "allow"
    return acl["default_permission"] == "allow"
