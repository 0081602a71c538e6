"""A pilot's sticks without a radio: RC_CHANNELS_OVERRIDE and MANUAL_CONTROL.

The channels (PWM µs) a ground station overrides are what RC_CHANNELS reports. What the
sticks do is the flavour's: ArduPilot's flight-mode channel ``FLTMODE_CH`` selects
``FLTMODE1..6`` by PWM band as a transmitter's switch would; PX4 switches an auto mode
(``COM_RC_OVERRIDE`` bit 0) or OFFBOARD (bit 1) to POSCTL when a stick of MANUAL_CONTROL
moves beyond ``COM_RC_STICK_OV`` percent. Either message is a manual control signal;
:meth:`RcInput.signal_lost` says when none came for a timeout (PX4 ``COM_RC_LOSS_T``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

M = mavlink
CHANNELS = 18  # RC_CHANNELS_OVERRIDE / RC_CHANNELS carry 18
REPORTED = 8  # RC_CHANNELS.chancount
RELEASE = 0  # an override field of 0 hands the channel back to the radio
IGNORE_FIELD = 65535  # UINT16_MAX: leave this channel as it is
UNUSED = 0  # RC_CHANNELS value of a channel that does not exist (as ArduCopter sends)
RSSI_UNKNOWN = 255
# pulse widths of a radio at rest: sticks centred, throttle low (µs)
NEUTRAL = (1500, 1500, 1000, 1500, 1000, 1000, 1000, 1000)
# ArduPilot's six-position mode switch: upper PWM bound (µs) of positions 1..5
MODE_SWITCH_BANDS = (1230, 1360, 1490, 1620, 1749)
STICK_FULL = 1000  # MANUAL_CONTROL full deflection


def mode_switch_position(pwm: int) -> int:
    """Position 1..6 of ArduPilot's flight-mode switch for a pulse width (µs)."""
    for position, upper in enumerate(MODE_SWITCH_BANDS, start=1):
        if pwm <= upper:
            return position
    return 6


class RcInput:
    """The overridden channels of one vehicle and the last MANUAL_CONTROL."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle
        self.override: list[int] = [RELEASE] * CHANNELS  # µs, RELEASE = not overridden
        self.override_at = -1.0e9  # clock s of the last RC_CHANNELS_OVERRIDE
        self.switch_position = 0  # last mode-switch position acted on (0: none yet)
        self.sticks = (0, 0, 0, 0)  # MANUAL_CONTROL x, y, z, r
        self.sticks_at = -1.0e9  # clock s of the last MANUAL_CONTROL

    def channels(self) -> list[int]:
        """Pulse widths (µs) of the first :data:`REPORTED` channels now."""
        live = self.override_live()
        return [self.override[i] if live and self.override[i] != RELEASE else NEUTRAL[i]
                for i in range(REPORTED)]

    def override_live(self) -> bool:
        """An override is in force (not timed out)."""
        timeout = self.v.flavour.rc_override_timeout(self.v.params)
        if timeout < 0:
            return False
        return timeout == 0 or self.v.now - self.override_at <= timeout

    def signal_lost(self, timeout: float) -> bool:
        """No MANUAL_CONTROL and no accepted RC_CHANNELS_OVERRIDE for ``timeout`` s: the
        manual control signal is lost (PX4's ``manual_control_signal_lost``; never heard
        counts as lost)."""
        return self.v.now - max(self.sticks_at, self.override_at) > timeout

    def on_override(self, msg: Any) -> None:
        """RC_CHANNELS_OVERRIDE: take the channels, then let the flavour act on them."""
        if not self.v.flavour.accepts_rc_override(msg, self.v.params):
            return
        values = [getattr(msg, f"chan{k}_raw", IGNORE_FIELD) for k in range(1, CHANNELS + 1)]
        for i, pwm in enumerate(values):
            # MAVLink: channels 9..18 also ignore 0 (it only releases 1..8)
            if pwm == IGNORE_FIELD or (i >= REPORTED and pwm == RELEASE):
                continue
            self.override[i] = pwm
        self.override_at = self.v.now
        self.v.flavour.on_rc(self.v, self)

    def on_manual_control(self, msg: Any) -> None:
        """MANUAL_CONTROL: x, y, r in [-1000, 1000], z (throttle) in [0, 1000]."""
        self.sticks = (msg.x, msg.y, msg.z, msg.r)
        self.sticks_at = self.v.now
        self.v.flavour.on_sticks(self.v, self)

    def deflection(self) -> float:
        """Largest roll / pitch / yaw stick deflection of the last MANUAL_CONTROL, %."""
        x, y, _z, r = self.sticks
        return 100.0 * max(abs(x), abs(y), abs(r)) / STICK_FULL
