"""Provision a vehicle's MAVLink 2 signing key with SETUP_SIGNING (``swarm-bridge keys
provision``).

Neither ArduPilot nor PX4 answers SETUP_SIGNING, so success is seen, not acknowledged:
after sending it, the link switches to the new key and waits for a heartbeat of the
vehicle that authenticates with it. Where the vehicle already signs, the SETUP_SIGNING
must itself be signed with the current key (ArduPilot drops unsigned messages on every
channel but the first; PX4 on every link), hence ``current``. PX4 refuses it while armed;
PX4 before v1.17 has no signing at all and ignores it, which shows as heartbeats that stay
unsigned.
"""

from __future__ import annotations

import time

import mavsign
from swarm_bridge.link import ConnectError, MavlinkLink


class ProvisionError(RuntimeError):
    """The vehicle did not take the key; the message says what was seen."""


def provision(connection: str, key: bytes, *, current: bytes | None = None,
              sysid: int | None = None, timeout: float = 10.0) -> int:
    """Give the autopilot on ``connection`` the signing ``key``; return its sysid.

    Parameters
    ----------
    current:
        The key the vehicle signs with now (``None`` if it does not sign yet).
    timeout:
        s to wait for the first heartbeat, and again for one signed with ``key``.

    Raises
    ------
    ProvisionError
        If no heartbeat arrives, or none authenticates with ``key`` within ``timeout``
        (a PX4 that is armed, or ``current`` wrong).
    """
    try:
        link = MavlinkLink(connection, sysid=sysid, signing_key=current)
    except ConnectError as exc:
        raise ProvisionError(str(exc)) from None
    try:
        try:
            target = link.wait_heartbeat(timeout=timeout)
        except ConnectError as exc:
            hint = "" if current is None else " (is the current key the vehicle's?)"
            raise ProvisionError(f"{exc}{hint}") from None
        link.send_setup_signing(key, mavsign.signing_timestamp(time.time()))
        link.setup_signing(key)
        seen = link.last_heartbeat
        end = time.monotonic() + timeout
        while link.last_heartbeat == seen:
            if time.monotonic() > end:
                raise ProvisionError(
                    f"vehicle {target} on {connection} sent no heartbeat signed with the new "
                    f"key within {timeout:g} s ({link.stats.signature_rejected} unsigned or "
                    "otherwise signed): not provisioned (a firmware without signing, such "
                    "as PX4 v1.16, ignores SETUP_SIGNING and goes on unsigned; a PX4 refuses "
                    "it while armed; a signing vehicle needs the current key)")
            link.poll()
            time.sleep(0.01)
        return target
    finally:
        link.close()
