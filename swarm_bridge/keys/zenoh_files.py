"""Complete Zenoh 1.x json5 configs for a mutual-TLS swarm with access control.

The router listens only on ``tls/HOST:PORT`` (``transport/link/protocols: ["tls"]``),
asks every client for a certificate from the swarm's CA (``enable_mtls``) and applies an
``access_control`` section (default ``deny``) whose subjects are certificate common names:

- ``agent-<k>`` may put only on ``PREFIX/<swarm>/state/<k>`` and declare only the
  liveliness token ``PREFIX/<swarm>/alive/<k>``;
- ``operator-<j>`` may put on ``PREFIX/<swarm>/command``;
- ``host-<h>`` (a process hosting several agents, as a ``sitl`` worker) may do what each
  of its agents may, and put its own statistics on ``PREFIX/<swarm>/sitl/worker/<h>``;
- every identity may declare subscribers, liveliness subscribers and liveliness queries
  under ``PREFIX/<swarm>/**``, and the router delivers (egress) anything under it;
- the router's own certificate (common name ``router``) may do anything under the swarm's
  keys, so that routers on several hosts can link;
- anything else a client sends is dropped (Zenoh drops a denied put silently).

Client configs connect to the router only: ``mode: "client"``, no listen endpoints, no
scouting, and ``connect/exit_on_failure`` so that a refused TLS handshake fails the
session at once (in any mode) instead of retrying silently. Paths inside the files are
absolute.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from swarm_bridge.keys.pki import Pem
from swarm_bridge.share.keys import alive_key, command_key, state_key, swarm_root

ROUTER_CN = "router"
_SUBSCRIBE = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
_EGRESS = ["put", "delete", "declare_subscriber", "liveliness_token",
           "declare_liveliness_subscriber", "liveliness_query", "query", "reply",
           "declare_queryable"]


def agent_cn(sysid: int) -> str:
    """The certificate common name of agent ``sysid``."""
    return f"agent-{sysid}"


def operator_cn(k: int) -> str:
    """The certificate common name of operator ``k``."""
    return f"operator-{k}"


def host_cn(h: int) -> str:
    """The certificate common name of host ``h`` (one session for several agents)."""
    return f"host-{h}"


def _rule(rule_id: str, messages: list[str], flow: str, key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "messages": messages, "flows": [flow], "permission": "allow",
            "key_exprs": key_exprs}


def access_control(prefix: str, swarm: str, agents: Iterable[int], operators: Iterable[int],
                   hosts: Mapping[int, Iterable[int]] | None = None) -> dict[str, Any]:
    """The router's ``access_control`` section (see the module docstring); ``hosts`` maps
    a host number to the sysids (among ``agents``) whose agents it runs."""
    root = swarm_root(prefix, swarm)
    agents = list(agents)
    operators = list(operators)
    hosts = {h: list(ids) for h, ids in (hosts or {}).items()}
    identities = ([agent_cn(s) for s in agents] + [operator_cn(k) for k in operators]
                  + [host_cn(h) for h in hosts])
    rules = [_rule("subscribe", _SUBSCRIBE, "ingress", [f"{root}/**"]),
             _rule("deliver", _EGRESS, "egress", [f"{root}/**"]),
             _rule("router-link", _EGRESS, "ingress", [f"{root}/**"]),
             _rule("command", ["put"], "ingress", [command_key(prefix, swarm)])]
    subjects = [{"id": cn, "cert_common_names": [cn]} for cn in [*identities, ROUTER_CN]]
    policies = [{"id": "everyone", "rules": ["subscribe", "deliver"],
                 "subjects": [*identities, ROUTER_CN]},
                {"id": "routers", "rules": ["router-link"], "subjects": [ROUTER_CN]}]
    if operators:
        policies.append({"id": "operators", "rules": ["command"],
                         "subjects": [operator_cn(k) for k in operators]})
    for sysid in agents:
        cn = agent_cn(sysid)
        rules.append(_rule(f"state-{sysid}", ["put"], "ingress",
                           [state_key(prefix, swarm, sysid)]))
        rules.append(_rule(f"alive-{sysid}", ["liveliness_token"], "ingress",
                           [alive_key(prefix, swarm, sysid)]))
        policies.append({"id": cn, "rules": [f"state-{sysid}", f"alive-{sysid}"],
                         "subjects": [cn]})
    for h, ids in hosts.items():
        unknown = sorted(set(ids) - set(agents))
        if unknown:
            raise ValueError(f"host {h} runs sysids {unknown} that are not among the agents")
        rules.append(_rule(f"host-{h}-statistics", ["put"], "ingress",
                           [f"{root}/sitl/worker/{h}"]))
        policies.append({"id": host_cn(h), "subjects": [host_cn(h)],
                         "rules": [f"host-{h}-statistics",
                                   *(f"{kind}-{s}" for s in ids for kind in ("state", "alive"))]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def router_config(listen: str, ca: Path, router: Pem, acl: dict[str, Any]) -> dict[str, Any]:
    """The router's config: listen on ``listen`` (a ``tls/`` endpoint), mTLS, ``acl``."""
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {
            "protocols": ["tls"],
            "tls": {"root_ca_certificate": str(ca),
                    "listen_certificate": str(router.cert),
                    "listen_private_key": str(router.key),
                    "connect_certificate": str(router.cert),
                    "connect_private_key": str(router.key),
                    "enable_mtls": True,
                    "verify_name_on_connect": True}}},
        "access_control": acl,
    }


def client_config(connect: str, ca: Path, identity: Pem) -> dict[str, Any]:
    """A client's config: connect to ``connect`` (the router's ``tls/`` endpoint) with the
    certificate ``identity``, nothing else."""
    return {
        "mode": "client",
        "connect": {"endpoints": [connect], "exit_on_failure": True},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {
            "protocols": ["tls"],
            "tls": {"root_ca_certificate": str(ca),
                    "connect_certificate": str(identity.cert),
                    "connect_private_key": str(identity.key),
                    "enable_mtls": True,
                    "verify_name_on_connect": True}}},
    }


def write_json5(path: Path, config: dict[str, Any], comment: str) -> None:
    """Write ``config`` to ``path`` as json5 (JSON with a leading ``//`` comment line)."""
    path.write_text(f"// {comment}\n{json.dumps(config, indent=2)}\n")
