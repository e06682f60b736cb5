"""A serial MAVLink link against a real pseudo-terminal "cable" that is pulled and replaced.

The cable (tests/ptycable.py) is a pty pair behind a symlink standing for
``/dev/ttyACM0``: pulling it closes the pair (the link reads end of file) and
removes the path; plugging it in makes a new pair at the same path, as a USB
autopilot re-enumerates after a reboot.
"""

from __future__ import annotations

import asyncio
import os
import time
from collections.abc import Callable
from typing import Any

import pytest
from neurotrack.service.mavlink.link import MavlinkLink, MavlinkLinkError
from neurotrack.service.mavlink.wire import SERIAL_RETRY_MAX_S, port_holder
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.ptycable import PtyCable, cable_folder, can_make_cables

pytestmark = [pytest.mark.contract,
              pytest.mark.skipif(not can_make_cables(), reason="needs /dev/shm and ptys")]


async def until(condition: Callable[[], bool], timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "condition not met in time"
        await asyncio.sleep(0.01)


def _autopilot_heartbeat() -> bytes:
    mav = mavlink2.MAVLink(None, 1, 1)
    return bytes(mav.heartbeat_encode(10, 3, 0, 0, 3).pack(mav))


@pytest.fixture
def cable() -> Any:
    with cable_folder() as folder:
        made = PtyCable(folder / "ttyACM0")
        yield made
        made.close()


def _heard(link: MavlinkLink) -> Callable[[], bool]:
    return lambda: link.last_heard_s(1, 1) is not None


async def test_a_device_absent_at_start_is_waited_for_and_used_once_it_appears(
        cable: PtyCable) -> None:
    async with MavlinkLink(f"{cable.path},115200", name="autopilot") as link:
        assert link.problem == f"device {cable.path} absent"
        await asyncio.sleep(0.5)
        cable.plug()
        await until(lambda: link.problem is None, timeout_s=5.0)
        await until(lambda: bool(cable.write(_autopilot_heartbeat())) and _heard(link)())
        await until(lambda: b"\xfd" in cable.read())  # our own HEARTBEAT reaches the device
        assert link.counters["connects"] == 1


async def test_a_pulled_cable_is_reopened_when_the_device_comes_back(cable: PtyCable) -> None:
    cable.plug()
    async with MavlinkLink(f"{cable.path},115200", name="autopilot") as link:
        await until(lambda: bool(cable.write(_autopilot_heartbeat())) and _heard(link)())
        cable.unplug()
        await until(lambda: link.problem is not None)
        assert "end of file" in (link.problem or "") or "absent" in (link.problem or "")
        await asyncio.sleep(3 * SERIAL_RETRY_MAX_S)  # long enough for the backoff to saturate
        heard_before = link.last_heard_s(1, 1)
        replugged = time.monotonic()
        cable.plug()
        await until(lambda: link.counters["connects"] == 2, timeout_s=5.0)
        # Back well within the 2 s backoff ceiling: the path's reappearance is watched.
        assert time.monotonic() - replugged < 1.0
        await until(lambda: bool(cable.write(_autopilot_heartbeat()))
                    and link.last_heard_s(1, 1) != heard_before)
        assert link.problem is None


async def test_a_second_link_on_a_held_port_fails_at_once_naming_port_and_holder(
        cable: PtyCable) -> None:
    cable.plug()
    async with MavlinkLink(f"{cable.path},115200", name="first"):
        second = MavlinkLink(f"{cable.path},115200", name="second")
        began = time.monotonic()
        with pytest.raises(MavlinkLinkError, match=rf"serial port {cable.path} is in use by "
                                                   rf"pid {os.getpid()} \("):
            await second.open()
        assert time.monotonic() - began < 1.0
        await second.close()


async def test_the_holder_of_a_port_is_found_from_its_lock(cable: PtyCable) -> None:
    cable.plug()
    assert port_holder(str(cable.path)) is None
    async with MavlinkLink(f"{cable.path},115200", name="first"):
        holder = port_holder(str(cable.path))
        assert holder is not None
        assert holder[0] == os.getpid()
    assert port_holder(str(cable.path)) is None
