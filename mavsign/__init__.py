"""MAVLink 2 signing helpers and the fast frame writer, shared by ``swarm_bridge`` (the
agents) and ``vehicle_sim`` (the vehicles), in a package of their own so that neither
imports the other.

- :mod:`.keyfile`: the key file (32 bytes as 64 hex characters on one line);
- :mod:`.clock`: signing timestamps (10 µs since 2015-01-01) that never go backwards
  across restarts;
- :mod:`.guard`: a signature check that verifies the hash before it touches the replay
  table, so a forged packet cannot jam a stream (pymavlink 2.4.50 stores the timestamp
  first);
- :mod:`.framing`: MAVLink 2 frames (signed or not) packed as pymavlink packs them, with
  pre-built packers: the vehicles' telemetry and the agents' setpoints.
"""

from mavsign.clock import TimestampStore, signing_timestamp
from mavsign.guard import JAM_SAFE, check_signature, install_guard
from mavsign.keyfile import KEY_BYTES, KeyFileError, new_key, read_key, write_key

__all__ = ["JAM_SAFE", "KEY_BYTES", "KeyFileError", "TimestampStore", "check_signature",
           "install_guard", "new_key", "read_key", "signing_timestamp", "write_key"]
