"""zenoh mutual TLS and access control for a rig (``--keys DIR``).

Two layers, both enforced by zenoh itself on every node (docs/security.md):

1. **Mutual TLS** (``transport/link/tls``, ``enable_mtls``): a node listens
   and connects on ``tls/`` endpoints only, presents the certificate of its
   role and accepts only peers whose certificate the rig's own CA signed. A
   peer without a certificate, or with one from another CA, never completes
   the handshake and receives nothing.
2. **Access control by certificate common name** (``access_control``,
   default *deny*): what a peer may *send* to this node depends on the role
   its certificate names:

   ========  =====================================================================
   role      may send (ingress of every other node)
   ========  =====================================================================
   master    ``put`` command, heartbeat/master; ``query`` claim; liveliness alive/master/*
   slave     ``put`` feedback, events, status, heartbeat/slave; queryable + ``reply`` claim;
             liveliness alive/slave/*
   observer  subscriptions and liveliness subscriptions/queries only
   router    anything (a router relays others' messages; it runs the same rules itself)
   ========  =====================================================================

   Every role may subscribe (declare subscribers, liveliness subscribers and
   queries) on the rig's keys; everything a node sends (egress) is allowed:
   who may *act* on the rig is decided where the message arrives.

zenoh 1.10's Python API does not say which session a sample or query came
from (``Sample.source_info`` is ``None`` unless the *sender* fills it in,
so it proves nothing); the claim is therefore bound to its session by a
per-claim secret carried only in the claim's reply (:mod:`teleop.protocol.auth`).
"""

from __future__ import annotations

import json
from typing import Any

import zenoh

from teleop.protocol.credentials import ROLES, KeysDir
from teleop.core.errors import UserError
from teleop.protocol.keys import RigKeys


def _rule(rule_id: str, messages: list[str], keys: list[str], flows: tuple[str, ...] = ("ingress",)) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": list(flows), "messages": messages, "key_exprs": keys}


_SUBSCRIBE = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
_EVERY_MESSAGE = [
    "put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
    "liveliness_token", "declare_liveliness_subscriber", "liveliness_query",
]


def access_control(rig_id: str) -> dict[str, Any]:
    """The ``access_control`` section for a node of rig ``rig_id`` (same on every node)."""
    k = RigKeys(rig_id)
    rules = [
        _rule("subscribe", _SUBSCRIBE, [k.everything]),
        _rule("send", _EVERY_MESSAGE, [k.everything], flows=("egress",)),
        _rule("master", ["put", "delete"], [k.command, k.heartbeat_master]),
        _rule("master-claim", ["query"], [k.claim]),
        _rule("master-alive", ["liveliness_token"], [k.alive("master")]),
        _rule("slave", ["put", "delete"], [k.feedback, k.events, k.status, k.heartbeat_slave]),
        _rule("slave-claim", ["declare_queryable", "reply"], [k.claim]),
        _rule("slave-alive", ["liveliness_token"], [k.alive("slave")]),
        _rule("relay", _EVERY_MESSAGE, [k.everything]),
    ]
    subjects = [{"id": role, "cert_common_names": [role]} for role in ROLES]
    everyone = list(ROLES)
    policies = [
        {"id": "everyone", "rules": ["subscribe", "send"], "subjects": everyone},
        {"id": "master", "rules": ["master", "master-claim", "master-alive"], "subjects": ["master"]},
        {"id": "slave", "rules": ["slave", "slave-claim", "slave-alive"], "subjects": ["slave"]},
        {"id": "router", "rules": ["relay"], "subjects": ["router"]},
    ]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def tls_section(keys: KeysDir, role: str) -> dict[str, Any]:
    """``transport/link/tls`` for a node presenting the certificate of ``role``."""
    cert, key = str(keys.cert(role)), str(keys.key(role))
    return {
        "root_ca_certificate": str(keys.ca_cert),
        "listen_certificate": cert,
        "listen_private_key": key,
        "connect_certificate": cert,
        "connect_private_key": key,
        "enable_mtls": True,
        "verify_name_on_connect": True,
    }


def secure(cfg: zenoh.Config, keys: KeysDir, role: str, rig_id: str) -> None:
    """Add mutual TLS with ``role``'s certificate and the rig's access control to ``cfg``.

    Raises
    ------
    UserError
        A file the role needs is missing or readable by others, or an
        endpoint already in ``cfg`` is not ``tls/``.
    """
    keys.require(role)
    for section in ("listen/endpoints", "connect/endpoints"):
        endpoints = _endpoints(cfg, section)
        plain = [e for e in endpoints if not e.startswith("tls/")]
        if plain:
            raise UserError(
                f"--keys: {section.split('/')[0]} endpoint {plain[0]} is not tls/ "
                "(with keys every endpoint is tls/HOST:PORT; plain tcp/udp would bypass authentication)"
            )
    cfg.insert_json5("transport/link/tls", json.dumps(tls_section(keys, role)))
    cfg.insert_json5("access_control", json.dumps(access_control(rig_id)))


def _endpoints(cfg: zenoh.Config, section: str) -> list[str]:
    try:
        value = json.loads(cfg.get_json(section))
    except zenoh.ZError:
        return []
    if isinstance(value, dict):  # per-mode form {router: [...], peer: [...], client: [...]}
        return [e for eps in value.values() for e in (eps or [])]
    return list(value or [])


def router_config(keys: KeysDir, rig_id: str) -> dict[str, Any]:
    """The TLS and access-control sections of a ``zenohd`` configuration for the rig's router."""
    keys.require("router")
    return {"transport": {"link": {"tls": tls_section(keys, "router")}}, "access_control": access_control(rig_id)}


def _main(argv: list[str]) -> int:
    import sys
    from pathlib import Path

    if len(argv) != 3 or argv[0] != "router-config":
        print("usage: python -m teleop.link.security router-config KEYS_DIR RIG_ID", file=sys.stderr)
        return 2
    try:
        print(json.dumps(router_config(KeysDir(Path(argv[1])), argv[2]), indent=2))
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    import sys

    raise SystemExit(_main(sys.argv[1:]))
