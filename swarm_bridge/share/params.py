"""The ``[zenoh]`` section: how a process joins the Zenoh network that carries the swarm,
and the ``[share]`` section: which states a process subscribes to.

:func:`check_endpoint` is the endpoint grammar the loader applies to ``connect`` and
``listen``; :mod:`.session` turns the section into a :class:`zenoh.Config`.
"""

from __future__ import annotations

import re
from typing import Annotated

from swarm_bridge.section import Section, check, non_negative, one_of

_ENDPOINT_IP = re.compile(
    r"^(?P<proto>tcp|udp|tls|quic|ws)/(?P<host>\[[0-9A-Fa-f:.%]+\]|[A-Za-z0-9_.-]+)"
    r":(?P<port>[0-9]{1,5})(?P<rest>[?#].*)?$"
)
_ENDPOINT_PATH = re.compile(r"^(unixsock-stream|unixpipe|serial|vsock)/.+$")
ZenohMode = one_of("peer", "client", "router")
KEY_SEGMENTS = r"^[^*$?#/]+(/[^*$?#/]+)*$"
"""Key expression segments without wildcards or an empty segment."""


def check_endpoint(endpoint: str) -> str | None:
    """Why ``endpoint`` is not a Zenoh endpoint (``tcp/host:port``, ...), or ``None`` if it is."""
    match = _ENDPOINT_IP.match(endpoint)
    if match:
        if int(match["port"]) > 65535:
            return f"port {match['port']} is above 65535"
        return None
    if _ENDPOINT_PATH.match(endpoint):
        return None
    return ("a Zenoh endpoint PROTO/HOST:PORT with PROTO in tcp, udp, tls, quic, ws "
            "(e.g. tcp/192.168.1.10:7447), or unixsock-stream/PATH, serial/DEV")


class ZenohConfig(Section):
    """Mode, endpoints, base json5 file, key prefix, scouting and lease of the session.

    The endpoint grammar (:func:`check_endpoint`) and the existence of ``config`` are
    checked by the loader.
    """

    mode: ZenohMode = "peer"  # Zenoh mode: peer, client or router
    connect: tuple[str, ...] = ()  # endpoints to connect to, e.g. tcp/192.168.1.10:7447
    listen: tuple[str, ...] = ()  # endpoints to listen on, e.g. tcp/0.0.0.0:7447
    config: str = ""  # a Zenoh json5 config file as the base; "" for none
    # first key segment(s): PREFIX/<swarm>/...
    prefix: Annotated[str, check("key segments without * $ ? # and no empty segment",
                                 pattern=KEY_SEGMENTS)] = "swarm"
    multicast_scouting: bool = False  # discover peers by UDP multicast (off: endpoints only)
    # s: link lease; a silent peer (no TCP close) is dropped after this
    lease: Annotated[float, check("a lease 0.5 s <= lease <= 3600 s", ge=0.5, le=3600.0)] = 10.0


class ShareConfig(Section):
    """Spatial cell keys (:mod:`.cells`): publish each state under its cell as well, and
    subscribe only to the cells in sight (``flock.b``) instead of every state.

    The rules against ``[flock]`` (``cell_side`` 0 or >= ``flock.b``, ``hysteresis`` <=
    half the side) are checked by the loader.
    """

    cells: bool = False  # subscribe to the cells in sight only (states also under cell keys)
    # m: side of a cell; 0 means flock.b (the smallest allowed)
    cell_side: Annotated[float, non_negative("a side >= flock.b, or 0 for flock.b")] = 0.0
    # m: publishing hysteresis at a cell border, and the subscriptions' margin
    hysteresis: Annotated[float, non_negative("a finite margin >= 0")] = 10.0
