"""PROTOCOL_VERSION (message 300), which pymavlink's ``ardupilotmega`` dialect lacks.

PX4 answers MAV_CMD_REQUEST_PROTOCOL_VERSION and MAV_CMD_REQUEST_MESSAGE 300 with it
(checked against PX4 1.16 SITL); ArduCopter refuses both. :class:`ProtocolVersionMessage`
packs it like the dialect's generated classes (common.xml: three uint16, two uint8[8]
hashes, CRC extra 217), so it goes through the vehicle's encoder, signing included.
"""

from __future__ import annotations

import struct
from typing import Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

PROTOCOL_VERSION_ID = 300
HASH_LEN = 8


class ProtocolVersionMessage(mavlink.MAVLink_message):
    """PROTOCOL_VERSION: ``version``, ``min_version``, ``max_version`` (MAVLink version x 100:
    200 = MAVLink 2) and the spec / library git hashes (8 bytes each)."""

    id = PROTOCOL_VERSION_ID
    msgname = "PROTOCOL_VERSION"
    fieldnames: ClassVar[list[str]] = ["version", "min_version", "max_version",
                                       "spec_version_hash", "library_version_hash"]
    crc_extra = 217
    unpacker = struct.Struct(f"<HHH{HASH_LEN}s{HASH_LEN}s")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int, min_version: int, max_version: int,
                 spec_version_hash: bytes = bytes(HASH_LEN),
                 library_version_hash: bytes = bytes(HASH_LEN)) -> None:
        super().__init__(self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.version = version
        self.min_version = min_version
        self.max_version = max_version
        self.spec_version_hash = spec_version_hash
        self.library_version_hash = library_version_hash

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(self.version, self.min_version, self.max_version,
                                     self.spec_version_hash, self.library_version_hash)
        return bytes(self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1))
