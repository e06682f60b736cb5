"""Acting on ArduPilot SITL through the observer's link, as an operator or the bench would.

Every change is confirmed from what ArduPilot reports (HEARTBEAT, PARAM_VALUE,
MISSION_ACK) and the command re-sent until it is, never trusted from an ACK.
Waits are bounded in simulated seconds (real time at the speedup, plus slack).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from .observer import Observer


def set_param(obs: Observer, name: str, value: float, timeout_s: float = 10.0) -> None:
    """PARAM_SET until PARAM_VALUE echoes the value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        obs.mav.param_set_send(1, 1, name.encode(), value,
                                mavlink2.MAV_PARAM_TYPE_REAL32)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            got = obs.params.get(name)
            if got is not None and math.isclose(got, value, rel_tol=1e-6, abs_tol=1e-6):
                return
            time.sleep(0.02)
    raise TimeoutError(f"ArduPilot did not confirm {name} = {value}")

def get_param(obs: Observer, name: str, timeout_s: float = 10.0) -> float:
    obs.params.pop(name, None)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        obs.mav.param_request_read_send(1, 1, name.encode(), -1)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            if name in obs.params:
                return obs.params[name]
            time.sleep(0.02)
    raise TimeoutError(f"ArduPilot did not report {name}")

def upload_mission(obs: Observer, items: Sequence[tuple[int, float, float]],
                   timeout_s: float = 20.0) -> int:
    """Upload a mission to ArduPilot: (frame, lat, lon) per item, item 0 = home.

    Returns the MISSION_ACK type (0 = accepted).
    """
    obs.mission_replies.clear()
    deadline = time.monotonic() + timeout_s
    obs.mav.mission_count_send(1, 1, len(items), 0)
    sent_count_s = time.monotonic()
    while time.monotonic() < deadline:
        if not obs.mission_replies:
            if time.monotonic() - sent_count_s > 1.5:
                obs.mav.mission_count_send(1, 1, len(items), 0)
                sent_count_s = time.monotonic()
            time.sleep(0.01)
            continue
        kind, value = obs.mission_replies.pop(0)
        if kind == "ack":
            return value
        frame, lat, lon = items[value]
        obs.mav.mission_item_int_send(1, 1, value, frame, mavlink2.MAV_CMD_NAV_WAYPOINT,
                                       0, 1, 0, 0, 0, 0, round(lat * 1e7),
                                       round(lon * 1e7), 0.0, 0)
    raise TimeoutError("ArduPilot did not finish the mission upload")

def wait_ready(obs: Observer, sim_s: float = 90.0, *, ardupilot: bool = True) -> None:
    """Until the vehicle has started (no longer INITIALISING) and the EKF has its origin
    (and, on ArduPilot, home and SIMSTATE): the vehicle can be armed soon.

    ArduPilot refuses arming for its first 20-40 simulated seconds (EKF, GPS);
    GPS_GLOBAL_ORIGIN answers a request only once the origin is set. Arming can
    still be refused a little longer ("Arm: ..." checks): :func:`arm_and_wait`
    retries. Our simulator (``ardupilot=False``) has no HOME_POSITION or SIMSTATE.
    """
    last = [0.0]

    def ready() -> bool:
        if (obs.origin is None or obs.home is None) and time.monotonic() - last[0] > 0.5:
            last[0] = time.monotonic()
            obs.request_message(mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
            if ardupilot:
                obs.request_message(mavlink2.MAVLINK_MSG_ID_HOME_POSITION)
        hb = obs.last_heartbeat()
        if hb is None or hb.mode == "INITIALISING":
            return False  # a mode set now would be overwritten when start-up ends
        if not ardupilot:
            return obs.origin is not None
        return obs.origin is not None and obs.home is not None and obs.truth != []

    obs.wait(ready, "EKF origin and home", sim_s=sim_s)


def arm_and_wait(obs: Observer, sim_s: float = 60.0) -> None:
    """Arm (retrying while ArduPilot refuses) until HEARTBEAT shows armed."""
    last = [0.0]

    def armed() -> bool:
        hb = obs.last_heartbeat()
        if hb is not None and hb.armed:
            return True
        if time.monotonic() - last[0] > 2.0 / obs.speedup + 0.1:
            last[0] = time.monotonic()
            obs.arm()
        return False

    obs.wait(armed, "armed", sim_s=sim_s)

def set_mode_and_wait(obs: Observer, mode: str, sim_s: float = 20.0) -> None:
    last = [0.0]

    def there() -> bool:
        if obs.mode_is(mode):
            return True
        if time.monotonic() - last[0] > 2.0 / obs.speedup + 0.1:
            last[0] = time.monotonic()
            obs.set_mode(mode)
        return False

    obs.wait(there, f"mode {mode}", sim_s=sim_s)
