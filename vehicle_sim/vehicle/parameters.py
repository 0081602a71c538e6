"""The parameter protocol: PARAM_REQUEST_LIST / _READ / PARAM_SET and PARAM_VALUE.

A full list is queued and drained a batch per service call (:data:`PARAMS_PER_SERVICE`),
as the real autopilots pace theirs. As both firmwares do (checked against their SITL), a
PARAM_REQUEST_READ or PARAM_SET of an unknown name is not answered, and PX4 ignores a
PARAM_SET whose type is not the parameter's. A non-finite value is refused (unlike PX4,
which stores it): silently on ArduPilot, as it does; PX4 answers with the kept value.
Every refused PARAM_SET counts in ``VehicleStats.params_refused``. ArduPilot answers a
request by name and a PARAM_SET with ``param_index`` 65535 (not the list's index).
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

    def send(self, i: int, by_name: bool = False) -> None:
        """PARAM_VALUE of the parameter at index ``i``; ``by_name``: answering a request by
        name or a PARAM_SET (the flavour's index for those)."""
        params = self.v.params
        spec = params.spec(i)
        value, ptype = params.encode(spec.name)
        index = self.v.flavour.named_param_index if by_name else None
        self.v.telemetry.mav.param_value_send(spec.name.encode(), value, ptype, len(params),
                                              i if index is None else index)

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
            self.send(params.index(name), by_name=True)

    def on_set(self, msg: Any) -> None:
        """PARAM_SET: store (the flavour's encoding), apply, echo PARAM_VALUE."""
        v = self.v
        f = v.flavour
        params = v.params
        name = param_name(msg.param_id)
        if name not in params or (f.param_type_must_match
                                  and msg.param_type != params.spec(params.index(name)).ptype):
            v.endpoint.stats.params_refused += 1
            return
        value = params.decode(name, msg.param_value, msg.param_type)
        if not math.isfinite(value):
            v.endpoint.stats.params_refused += 1
            if f.echoes_refused_param:
                self.send(params.index(name), by_name=True)
            return
        # like the real ones, a new MAV_SYS_ID/SYSID_THISMAV acts after a reboot only
        v.set_param(name, value)
        self.send(params.index(name), by_name=True)
