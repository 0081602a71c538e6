"""Free loopback ports for the parts of a SITL run (bound dynamically, never fixed)."""

from __future__ import annotations

import socket

MAX_TRIES = 200


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free on ``host`` a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def free_udp_block(count: int, host: str = "127.0.0.1") -> int:
    """The first of ``count`` consecutive UDP ports that were all free on ``host``.

    Raises ``OSError`` when no such block is found after a few hundred tries.
    """
    for _ in range(MAX_TRIES):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind((host, 0))
            base = int(probe.getsockname()[1])
        if base + count > 65535:
            continue
        held: list[socket.socket] = []
        try:
            for port in range(base, base + count):
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                held.append(sock)
                sock.bind((host, port))
            return base
        except OSError:
            continue
        finally:
            for sock in held:
                sock.close()
    raise OSError(f"no block of {count} free UDP ports on {host}")
