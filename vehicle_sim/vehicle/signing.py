"""MAVLink 2 signing of one simulated vehicle, as each autopilot does it (DESIGN section 5).

The vehicle keeps one pymavlink ``MAVLinkSigning`` state, shared by its encoder and every
peer's parser, as ArduPilot shares one ``signing`` struct and one ``signing_streams``
table across its channels: the replay table is per (sysid, compid, link id) whatever
address a packet came from, and the timestamp the vehicle signs with follows the wall
clock (ArduPilot's GPS-time update) and the newest authentic timestamp received.

Incoming frames are checked with :func:`mavsign.check_signature` (the hash before the
replay table), so one forged packet cannot jam a stream. With a key, an unsigned or badly
signed message is dropped unless the flavour lets it through
(``Flavour.unsigned_accepted``: ArduPilot RADIO_STATUS and RADIO, whose USB channel-0
exemption has no counterpart on the simulator's UDP ports; PX4 HEARTBEAT, RADIO_STATUS,
ADSB_VEHICLE and COLLISION). So SETUP_SIGNING is obeyed unsigned only while the vehicle
has no key; afterwards it must be signed with the current key. An all-zero key with
timestamp 0 turns signing off. The key is stored per vehicle; PX4 refuses SETUP_SIGNING
while armed (``Flavour.setup_signing_while_armed``), ArduPilot stores it in any state.
Neither answers SETUP_SIGNING; the simulator says what it did in a STATUSTEXT.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

import mavsign

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

LINK_ID = 0
"""The link id of the vehicle's signatures (its one UDP channel)."""
MAX_INITIAL_TIMESTAMP = 2**47
"""A SETUP_SIGNING initial_timestamp beyond this (the year 2059) is refused: it would leave
the 48-bit counter no room before it wraps."""
_BLANK = bytes(mavsign.KEY_BYTES)


class VehicleSigning:
    """The signing state of vehicle ``v``; ``key`` (32 bytes) turns signing on at boot."""

    def __init__(self, v: Vehicle, key: bytes | None = None,
                 wall: Callable[[], float] = time.time) -> None:
        self.v = v
        self._wall = wall
        self.state = mavlink.MAVLinkSigning()
        self.state.link_id = LINK_ID
        self.state.allow_unsigned_callback = self._allow_unsigned
        if key is not None:
            self.set_key(key, 0)

    @property
    def enabled(self) -> bool:
        """A key is set: outgoing messages are signed, incoming ones must be."""
        return self.state.secret_key is not None

    @property
    def key(self) -> bytes | None:
        """The current key (``None``: no signing)."""
        return self.state.secret_key

    def _allow_unsigned(self, _mav: Any, msg_id: int) -> bool:
        ok = msg_id in self.v.flavour.unsigned_accepted
        if ok:
            self.v.stats.rx_unsigned_accepted += 1
        return ok

    def set_key(self, key: bytes, initial_timestamp: int) -> None:
        """Use ``key`` from now on (all zeros with ``initial_timestamp`` 0: signing off).

        The timestamp becomes at least both ``initial_timestamp`` and the wall clock; the
        replay table is kept (frames under an old key fail the hash anyway).
        """
        if len(key) != mavsign.KEY_BYTES:
            raise ValueError(f"a signing key is {mavsign.KEY_BYTES} bytes, got {len(key)}")
        if key == _BLANK and initial_timestamp == 0:
            self.state.secret_key = None
            self.state.sign_outgoing = False
            return
        self.state.secret_key = bytes(key)
        self.state.sign_outgoing = True
        self.state.timestamp = max(self.state.timestamp, int(initial_timestamp),
                                   mavsign.signing_timestamp(self._wall()))

    def attach(self, mav: mavlink.MAVLink) -> None:
        """Make ``mav`` (the encoder or a peer's parser) use this state and the guard."""
        mav.signing = self.state
        mavsign.install_guard(mav)

    def tick(self) -> None:
        """Keep the signing timestamp at least the wall clock (before sending)."""
        if self.enabled:
            self.state.timestamp = max(self.state.timestamp,
                                       mavsign.signing_timestamp(self._wall()))

    def on_setup_signing(self, msg: Any) -> None:
        """SETUP_SIGNING (reaching here unsigned only while no key is set)."""
        v = self.v
        refusal = None
        if v.armed and not v.flavour.setup_signing_while_armed:
            refusal = "SETUP_SIGNING refused: vehicle armed"
        elif msg.initial_timestamp > MAX_INITIAL_TIMESTAMP:
            refusal = "SETUP_SIGNING refused: bad timestamp"
        if refusal is not None:
            v.stats.setup_signing_refused += 1
            v.telemetry.statustext(refusal, mavlink.MAV_SEVERITY_WARNING)
            return
        self.set_key(bytes(msg.secret_key), int(msg.initial_timestamp))
        v.stats.setup_signing_accepted += 1
        v.telemetry.statustext("Signing on" if self.enabled else "Signing off",
                               mavlink.MAV_SEVERITY_INFO)
