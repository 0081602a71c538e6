"""A MavlinkLink against a bare UDP socket that plays the autopilot, for protocol tests of
the link's receive path."""

from __future__ import annotations

import contextlib
import socket
from collections.abc import Callable, Iterator
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.link import MavlinkLink


@contextlib.contextmanager
def link_to_udp_autopilot() -> Iterator[tuple[MavlinkLink, Callable[[Any], None]]]:
    """``(link, send)``: a ``udpout`` link to a socket on 127.0.0.1, and ``send(msg)``
    packing a message as system 1, component 1 and sending it to the link (once the link's
    first heartbeat told the socket where the link is). Both are closed on exit."""
    autopilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    autopilot.bind(("127.0.0.1", 0))
    autopilot.settimeout(5.0)
    link = MavlinkLink(f"udpout:127.0.0.1:{autopilot.getsockname()[1]}")
    try:
        _, companion = autopilot.recvfrom(2048)  # the link's first heartbeat
        enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

        def send(msg: Any) -> None:
            autopilot.sendto(bytes(msg.pack(enc)), companion)

        yield link, send
    finally:
        link.close()
        autopilot.close()
