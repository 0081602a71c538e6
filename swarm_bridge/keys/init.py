"""``swarm-bridge keys init``: everything a secure swarm needs, written to one directory.

::

    DIR/ca.pem, ca.key                 the swarm's CA (keep ca.key off the vehicles)
    DIR/router.pem, router.key         the router's certificate (SAN: DNS and IP names)
    DIR/agent-<k>.pem, .key            one client certificate per agent (CN agent-<k>)
    DIR/operator-<j>.pem, .key         one per operator (CN operator-<j>)
    DIR/host-<h>.pem, .key             one per host of several agents, if any (CN host-<h>)
    DIR/mavlink-<k>.key                agent k's MAVLink 2 signing key (64 hex characters)
    DIR/router.json5                   the router's Zenoh config (listen, mTLS, ACL)
    DIR/agent-<k>.json5, operator-<j>.json5, host-<h>.json5   each client's Zenoh config
"""

from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass, field
from pathlib import Path

import mavsign
from swarm_bridge.keys.pki import CertificateAuthority
from swarm_bridge.keys.zenoh_files import (
    ROUTER_CN,
    access_control,
    agent_cn,
    client_config,
    host_cn,
    operator_cn,
    router_config,
    write_json5,
)

_ENDPOINT = re.compile(r"^tls/(?:\[(?P<v6>[0-9A-Fa-f:.]+)\]|(?P<host>[^\s/:\[\]]+)):(?P<port>\d+)$")
_UNSPECIFIED = ("0.0.0.0", "::")


@dataclass(frozen=True)
class TlsEndpoint:
    """A parsed ``tls/HOST:PORT`` endpoint (``HOST`` a name, IPv4 or ``[IPv6]``)."""

    host: str
    port: int

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"tls/{host}:{self.port}"

    @property
    def unspecified(self) -> bool:
        """The host is 0.0.0.0 or ``::`` (listen on every interface)."""
        return self.host in _UNSPECIFIED


def parse_tls_endpoint(text: str) -> TlsEndpoint:
    """Parse ``tls/HOST:PORT``.

    Raises
    ------
    ValueError
        If ``text`` is not a ``tls/`` endpoint with a port 1..65535.
    """
    match = _ENDPOINT.match(text)
    if match is None or not 1 <= int(match["port"]) <= 65535:
        raise ValueError(f"expected a Zenoh TLS endpoint tls/HOST:PORT, got {text!r}")
    host = match["v6"] or match["host"]
    if match["v6"]:
        ipaddress.IPv6Address(host)
    return TlsEndpoint(host, int(match["port"]))


def parse_id_range(text: str) -> list[int]:
    """``"1-10"``, ``"3"`` or ``"1-4,7"`` as sorted sysids 1..255.

    Raises
    ------
    ValueError
        On anything else (empty, reversed range, an id outside 1..255).
    """
    ids: set[int] = set()
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if m is None:
            raise ValueError(f"expected ids like 1-10 or 1,3,5, got {text!r}")
        lo, hi = int(m[1]), int(m[2] or m[1])
        if not 1 <= lo <= hi <= 255:
            raise ValueError(f"ids must be 1..255 and ranges ascending, got {part.strip()!r}")
        ids.update(range(lo, hi + 1))
    return sorted(ids)


@dataclass
class KeySet:
    """What :func:`init_keys` wrote: the Zenoh config file of every identity, the MAVLink
    key file of every agent."""

    directory: Path
    router: Path
    agents: dict[int, Path] = field(default_factory=dict)
    operators: dict[int, Path] = field(default_factory=dict)
    hosts: dict[int, Path] = field(default_factory=dict)
    mavlink: dict[int, Path] = field(default_factory=dict)


def init_keys(directory: Path, *, swarm: str, agents: list[int], operators: int,
              router: TlsEndpoint, names: tuple[str, ...] = (),
              prefix: str = "swarm", hosts: dict[int, list[int]] | None = None) -> KeySet:
    """Write a CA, certificates, MAVLink keys and Zenoh configs to ``directory``.

    Parameters
    ----------
    router:
        Where the router listens. Clients connect to it, or, when its host is 0.0.0.0 or
        ``::``, to the first of ``names`` on the same port.
    names:
        Further DNS names or IP addresses clients may use for the router (SAN entries);
        ``localhost`` and 127.0.0.1 are always added.
    hosts:
        Host number -> sysids of the agents one process runs on one Zenoh session (a
        ``sitl`` worker): a ``host-<h>`` identity allowed what those agents are.

    Raises
    ------
    ValueError
        On a bad swarm id or prefix, or an unspecified router host without ``names``.
    FileExistsError
        If ``directory`` already holds a CA (keys are never overwritten).
    """
    acl = access_control(prefix, swarm, agents, range(1, operators + 1), hosts)
    if router.unspecified and not names:
        raise ValueError(f"the router listens on {router}: give the name or address clients "
                         "connect to (--name HOST)")
    directory = directory.resolve()
    directory.mkdir(parents=True, exist_ok=True)
    if (directory / "ca.pem").exists():
        raise FileExistsError(f"{directory} already holds a CA (ca.pem); keys are never "
                              "overwritten: choose an empty directory")
    sans = [n for n in (router.host, *names) if n not in _UNSPECIFIED]
    sans += [n for n in ("localhost", "127.0.0.1") if n not in sans]
    connect = router if not router.unspecified else TlsEndpoint(names[0], router.port)
    ca = CertificateAuthority.create(directory, f"swarm {swarm}")
    router_pem = ca.issue(directory, ROUTER_CN, server_names=tuple(sans))
    keyset = KeySet(directory, directory / "router.json5")
    write_json5(keyset.router, router_config(str(router), ca.pem.cert, router_pem, acl),
                f"Zenoh router of swarm {swarm}: mTLS on {router}, access control")
    for sysid in agents:
        cn = agent_cn(sysid)
        pem = ca.issue(directory, cn)
        keyset.agents[sysid] = directory / f"{cn}.json5"
        write_json5(keyset.agents[sysid], client_config(str(connect), ca.pem.cert, pem),
                    f"Zenoh client {cn} of swarm {swarm}, connects to {connect}")
        keyset.mavlink[sysid] = directory / f"mavlink-{sysid}.key"
        mavsign.write_key(keyset.mavlink[sysid], mavsign.new_key())
    clients = [(keyset.operators, k, operator_cn(k)) for k in range(1, operators + 1)]
    clients += [(keyset.hosts, h, host_cn(h)) for h in (hosts or {})]
    for table, k, cn in clients:
        pem = ca.issue(directory, cn)
        table[k] = directory / f"{cn}.json5"
        write_json5(table[k], client_config(str(connect), ca.pem.cert, pem),
                    f"Zenoh client {cn} of swarm {swarm}, connects to {connect}")
    return keyset
