"""The parameter protocol: PARAM_REQUEST_LIST / _READ / PARAM_SET and PARAM_VALUE.

A full list is queued and drained a batch per service call (:data:`PARAMS_PER_SERVICE`),
as the real autopilots pace theirs. A PARAM_SET of an unknown name or a non-finite value
gets a STATUSTEXT and no PARAM_VALUE.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

PARAMS_PER_SERVICE = 20


def param_name(raw: Any) -> str:
    """The name in a PARAM_* ``param_id`` (bytes or str, NUL-padded)."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0]


class ParamProtocol:
    """Parameter protocol of one vehicle."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle
        self.queue: list[int] = []

    def send(self, i: int) -> None:
        """PARAM_VALUE of the parameter at index ``i``."""
        params = self.v.params
        spec = params.spec(i)
        value, ptype = params.encode(spec.name)
        self.v.telemetry.mav.param_value_send(spec.name.encode(), value, ptype, len(params), i)

    def drain(self) -> None:
        """Send the next batch of a requested list."""
        batch, self.queue = self.queue[:PARAMS_PER_SERVICE], self.queue[PARAMS_PER_SERVICE:]
        for i in batch:
            self.send(i)

    def on_request_list(self, msg: Any) -> None:
        """PARAM_REQUEST_LIST: queue every parameter."""
        self.queue = list(range(len(self.v.params)))

    def on_request_read(self, msg: Any) -> None:
        """PARAM_REQUEST_READ by index (>= 0) or by name."""
        params = self.v.params
        if msg.param_index >= 0:
            if msg.param_index < len(params):
                self.send(msg.param_index)
            return
        name = param_name(msg.param_id)
        if name in params:
            self.send(params.index(name))

    def on_set(self, msg: Any) -> None:
        """PARAM_SET: store (the flavour's encoding), apply, echo PARAM_VALUE."""
        v = self.v
        name = param_name(msg.param_id)
        if name not in v.params:
            v.telemetry.statustext(f"Unknown parameter {name}"[:50], key="param",
                                   min_interval=0.5)
            return
        value = v.params.decode(name, msg.param_value, msg.param_type)
        if not math.isfinite(value):
            v.telemetry.statustext(f"{name}: invalid value", key="param", min_interval=0.5)
            return
        # like the real ones, a new MAV_SYS_ID/SYSID_THISMAV acts after a reboot only
        v.set_param(name, value)
        self.send(v.params.index(name))
