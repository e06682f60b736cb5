"""Fuzz entry points: the program's input surfaces, fed one hostile input at a time.

Each :class:`Target` wraps the real code a stranger's input reaches (no fakes of it):

==================  =========================================================
``mavlink-autopilot``  bytes into the autopilot link: ``MavlinkTransport``'s
                    ``MavlinkLink`` (parser, signing off) and its handlers
``mavlink-gcs``     bytes into the ground-station link: a ``MavlinkLink`` with
                    the real ``MissionServer`` (and its path check) behind it
``mission-server``  decoded mission-protocol messages with any field values,
                    straight into ``MissionServer.handle`` (+ ``poll``)
``can``             CAN frames (any id, length, flags, payload) into
                    ``CanTransport.on_frame`` and the DBC codec
``config``          YAML text through ``load_config`` (a real file)
``waypoint-files``  text in every format through ``parse_text``
``url``             strings through ``parse_link_url``
==================  =========================================================

A run of an input either returns (accepted, or refused in the protocol's way and
counted as a *rejection*) or raises; the only exceptions that count as refusals are
the documented error types (``ConfigError``, ``WaypointFileError``, ``ValueError``
from the URL parser). Anything else, and any handler fault the MAVLink link
contained (``handler_errors``), is an *unhandled exception*: a bug.

Inputs come from a seeded generator (``generate(rng)``): structure-aware (a valid
MAVLink 2 frame of a message the daemon reads, with random field values including
NaN, inf and extremes; a near-valid file) and then, often, mutated at the byte or
character level (bit flips, truncation, duplication, splices, random insertions).
The Hypothesis tests drive the same targets with their own strategies.
"""

from __future__ import annotations

import math
import random
import struct
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
from neurotrack.service.canbus.transport import CanTransport
from neurotrack.service.config import ConfigError, load_config
from neurotrack.service.mavlink.link import MavlinkLink
from neurotrack.service.mavlink.transport import MavlinkTransport, MavlinkTransportOptions
from neurotrack.service.mission.files import FORMATS, WaypointFileError, parse_text
from neurotrack.service.mission.pathcheck import path_problem
from neurotrack.service.mission.server import MissionServer
from neurotrack.service.mission.store import MissionStore
from neurotrack.service.transports.base import GlobalOrigin
from pymavlink.dialects.v20 import ardupilotmega as mav

from neurotrack.link.urls import parse_link_url
from neurotrack.waypoints import PathLimits

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"

# What the daemon reads (and a few it does not, so the ignore path is fuzzed too).
MESSAGES = [mav.mavlink_map[i] for i in (
    mav.MAVLINK_MSG_ID_HEARTBEAT, mav.MAVLINK_MSG_ID_ATTITUDE,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, mav.MAVLINK_MSG_ID_STATUSTEXT,
    mav.MAVLINK_MSG_ID_COMMAND_LONG, mav.MAVLINK_MSG_ID_COMMAND_INT, mav.MAVLINK_MSG_ID_COMMAND_ACK,
    mav.MAVLINK_MSG_ID_MISSION_COUNT, mav.MAVLINK_MSG_ID_MISSION_ITEM,
    mav.MAVLINK_MSG_ID_MISSION_ITEM_INT, mav.MAVLINK_MSG_ID_MISSION_REQUEST,
    mav.MAVLINK_MSG_ID_MISSION_REQUEST_INT, mav.MAVLINK_MSG_ID_MISSION_REQUEST_LIST,
    mav.MAVLINK_MSG_ID_MISSION_ACK, mav.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
    mav.MAVLINK_MSG_ID_MISSION_SET_CURRENT, mav.MAVLINK_MSG_ID_MISSION_CURRENT,
    mav.MAVLINK_MSG_ID_SYS_STATUS, mav.MAVLINK_MSG_ID_PARAM_SET,
    mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ, mav.MAVLINK_MSG_ID_RADIO_STATUS,
    mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED, mav.MAVLINK_MSG_ID_TIMESYNC,
)]
MISSION_MESSAGES = [m for m in MESSAGES if m.msgname.startswith("MISSION")] + [
    mav.MAVLink_command_long_message, mav.MAVLink_command_int_message]
_INT_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535),
               "int16_t": (-32768, 32767), "uint32_t": (0, 2**32 - 1),
               "int32_t": (-(2**31), 2**31 - 1), "uint64_t": (0, 2**64 - 1),
               "int64_t": (-(2**63), 2**63 - 1)}
_FLOATS = [0.0, -0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 1e38, -1e38, 3.4e38, 1e-45,
           65535.0, 2.0**31, 1e23, 0.5, 224.0, 16.0]
_COMMANDS = (16, 16, 16, 178, 178, 19, 17, 224, 0, 21, 177)  # waypoint, speed, hold/loiter...
_FRAMES = (0, 1, 3, 5, 6, 2, 10)
_IDS = [(1, 1), (255, 190), (1, 191), (200, 1), (0, 0), (255, 0), (1, 0)]


def field_value(rng: random.Random, ftype: str, length: int) -> Any:
    """A random value of a MAVLink field type (arrays as lists, char as bytes)."""
    if ftype == "char":
        return bytes(rng.randrange(256) for _ in range(rng.randrange(length + 1)))
    if length:
        return [field_value(rng, ftype, 0) for _ in range(length)]
    if ftype in ("float", "double"):
        return rng.choice(_FLOATS) if rng.random() < 0.5 else rng.uniform(-1e6, 1e6)
    lo, hi = _INT_RANGES[ftype]
    return rng.choice([lo, hi, 0, 1, rng.randint(lo, hi)])


def random_message(rng: random.Random, classes: list[Any] | None = None,
                   target: tuple[int, int] | None = None) -> Any:
    """A message of one of ``classes`` with every field random (targets often ours)."""
    cls = rng.choice(classes or MESSAGES)
    values = [field_value(rng, t, n)
              for t, n in zip(cls.fieldtypes, cls.array_lengths, strict=True)]
    names = list(cls.fieldnames)
    if target is not None and rng.random() < 0.8:
        for name, value in zip(("target_system", "target_component"), target, strict=True):
            if name in names:
                values[names.index(name)] = value
    # Mostly the commands and frames a rover mission holds, so their checks are reached.
    for name, likely in (("command", _COMMANDS), ("frame", _FRAMES), ("mission_type", (0, 0, 255))):
        if name in names and rng.random() < 0.7:
            values[names.index(name)] = rng.choice(likely)
    return cls(*values)


def pack(msg: Any, rng: random.Random) -> bytes:
    """The frame on the wire (MAVLink 2), as one of a few senders."""
    sysid, compid = rng.choice(_IDS)
    sender = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    sender.seq = rng.randrange(256)
    try:
        return bytes(msg.pack(sender))
    except (struct.error, OverflowError, ValueError, TypeError):
        return bytes(rng.randrange(256) for _ in range(rng.randrange(300)))


def mutate_bytes(data: bytes, rng: random.Random) -> bytes:
    """A few random edits: flips, truncation, duplication, splices, insertions."""
    buf = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(5)
        if op == 0 and buf:
            i = rng.randrange(len(buf))
            buf[i] ^= 1 << rng.randrange(8)
        elif op == 1 and buf:
            del buf[rng.randrange(len(buf)):]
        elif op == 2:
            buf += buf[: rng.randrange(len(buf) + 1)]
        elif op == 3 and buf:
            i = rng.randrange(len(buf))
            buf[i:i] = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 16)))
        else:
            buf += bytes([0xFD]) + bytes(rng.randrange(256) for _ in range(rng.randrange(40)))
    return bytes(buf)


def mutate_text(text: str, rng: random.Random) -> str:
    """Character-level edits of text, with the characters hostile files carry."""
    specials = ["\0", "\t", "\n", ":", "-", "[", "]", "{", "}", "&a", "*a", "!!python/object",
                "nan", "inf", "1e999", "9" * 500, "\uff11", "\u0661", "\ufeff", "'", '"', ",",
                "#", "%YAML 1.1\n", "---\n", "...\n", "? ", "|", ">", "@"]
    chars = list(text)
    for _ in range(rng.randint(1, 6)):
        op = rng.randrange(4)
        i = rng.randrange(len(chars) + 1)
        if op == 0:
            chars[i:i] = list(rng.choice(specials))
        elif op == 1 and chars:
            del chars[i: i + rng.randrange(1, 20)]
        elif op == 2 and chars:
            j = rng.randrange(len(chars))
            chars[i:i] = chars[j: j + rng.randrange(1, 40)]
        else:
            chars[i:i] = [chr(rng.randrange(0x20, 0x3000))]
    return "".join(chars)


class Target:
    """One entry point. ``run(x)`` returns True if ``x`` was refused (a rejection)."""

    name = ""

    def generate(self, rng: random.Random) -> Any:
        raise NotImplementedError

    def run(self, value: Any) -> bool:
        raise NotImplementedError

    def faults(self) -> int:
        """Exceptions the code under test contained itself (a bug each)."""
        return 0

    def close(self) -> None:
        """Release what the target holds."""


class _Recorder:
    """What a reply link needs (``send``): the replies, packed as on a wire."""

    def __init__(self) -> None:
        self.mav = mav.MAVLink(None, srcSystem=1, srcComponent=191)
        self.sent = 0

    def send(self, msg: Any) -> None:
        msg.pack(self.mav)  # a reply that cannot be packed would raise here
        self.sent += 1


class MavlinkAutopilotTarget(Target):
    name = "mavlink-autopilot"

    def __init__(self) -> None:
        self.transport = MavlinkTransport(MavlinkTransportOptions(url="udpin:127.0.0.1:0"))
        self.link = self.transport.link

    def generate(self, rng: random.Random) -> bytes:
        frame = pack(random_message(rng, target=(1, 191)), rng)
        return mutate_bytes(frame, rng) if rng.random() < 0.4 else frame

    def run(self, value: bytes) -> bool:
        before = self.transport.counters.poses_rejected
        accepted = self.link.feed(value)
        return not accepted or self.transport.counters.poses_rejected != before

    def faults(self) -> int:
        return self.link.counters["handler_errors"]


class MavlinkGcsTarget(Target):
    name = "mavlink-gcs"

    def __init__(self) -> None:
        self.folder = tempfile.TemporaryDirectory(prefix="fuzz-gcs-")
        self.now = 0.0
        self.server = MissionServer(
            store=MissionStore(Path(self.folder.name) / "mission.json"),
            origin=lambda: GlobalOrigin(47.397742, 8.545594, 488.0, 0.0),
            on_mission=lambda _m: None, clock=lambda: self.now,
            check=lambda m: path_problem(m, PathLimits()))
        self.link = MavlinkLink("udpin:127.0.0.1:0", name="gcs", heartbeat_rate_hz=0.0)
        self.link.add_handler(self.server.handle)

    def generate(self, rng: random.Random) -> bytes:
        frame = pack(random_message(rng, MISSION_MESSAGES + MESSAGES[:6], (1, 191)), rng)
        return mutate_bytes(frame, rng) if rng.random() < 0.3 else frame

    def run(self, value: bytes) -> bool:
        self.now += 0.05
        accepted = self.link.feed(value)
        self.server.poll(self.now)
        return not accepted

    def faults(self) -> int:
        return self.link.counters["handler_errors"]

    def close(self) -> None:
        self.folder.cleanup()


class MissionServerTarget(Target):
    """Decoded messages straight into the server: every field value reaches it."""

    name = "mission-server"

    def __init__(self) -> None:
        self.folder = tempfile.TemporaryDirectory(prefix="fuzz-mission-")
        self.now = 0.0
        self.reply = _Recorder()
        self.server = MissionServer(
            store=MissionStore(Path(self.folder.name) / "mission.json"),
            origin=lambda: GlobalOrigin(47.397742, 8.545594, 488.0, 0.0),
            on_mission=lambda _m: None, clock=lambda: self.now,
            check=lambda m: path_problem(m, PathLimits()))
        self.parser = mav.MAVLink(None)
        self._refusals = 0

    def generate(self, rng: random.Random) -> Any:
        if rng.random() < 0.3:
            return self._upload(rng)
        return pack(random_message(rng, MISSION_MESSAGES, (1, 191)), rng)

    @staticmethod
    def _upload(rng: random.Random) -> bytes:
        """A whole upload from one sender, items with hostile fields, in one input."""
        sender = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        n = rng.randint(1, 6)
        frames = [mav.MAVLink_mission_count_message(1, 191, n, 0).pack(sender)]
        for seq in range(n):
            cls = rng.choice([mav.MAVLink_mission_item_int_message,
                              mav.MAVLink_mission_item_message])
            item = random_message(rng, [cls], (1, 191))
            item.seq = seq if rng.random() < 0.9 else rng.randrange(8)
            if rng.random() < 0.5:  # a plausible place, so more uploads complete
                item.frame = 1
                scale = 1e4 if cls is mav.MAVLink_mission_item_int_message else 1.0
                x, y = rng.uniform(-500, 500), rng.uniform(-500, 500)
                item.x, item.y = (round(x * scale), round(y * scale)) if scale != 1.0 else (x, y)
                item.mission_type = 0
            try:
                frames.append(item.pack(sender))
            except (struct.error, OverflowError, ValueError, TypeError):
                continue
        return b"".join(bytes(f) for f in frames)

    def run(self, value: bytes) -> bool:
        self.now += rng_step(value)
        try:
            msgs = self.parser.parse_buffer(value) or []
        except mav.MAVError:
            return True
        replies = self.reply.sent
        for msg in msgs:
            self.server.handle(msg, self.reply)
        self.server.poll(self.now)
        return not msgs or self.reply.sent == replies

    def close(self) -> None:
        self.folder.cleanup()


def rng_step(value: bytes) -> float:
    """A time step derived from the input (so timeouts are exercised too) [s]."""
    return 0.3 if value and value[-1] % 7 == 0 else 0.01


class CanTarget(Target):
    name = "can"

    def __init__(self) -> None:
        self.transport = CanTransport()
        self.ids = [*self.transport.codec.pose_frame_ids, self.transport.codec.command.frame_id]

    def generate(self, rng: random.Random) -> can.Message:
        if rng.random() < 0.7:
            frame_id, extended = rng.choice(self.ids), rng.random() < 0.1
        else:
            extended = rng.random() < 0.5
            frame_id = rng.randrange(2**29 if extended else 2**11)
        data = bytes(rng.randrange(256) for _ in range(rng.choice([0, 1, 7, 8, 8, 8, 12, 64])))
        return can.Message(arbitration_id=frame_id, is_extended_id=extended, data=data,
                           is_remote_frame=rng.random() < 0.05,
                           is_error_frame=rng.random() < 0.02, is_fd=len(data) > 8,
                           check=False)

    def run(self, value: can.Message) -> bool:
        """Refused: a rejected pose frame, an error frame, or a frame of no pose id."""
        counters = self.transport.counters
        before = counters.poses_rejected, dict(counters.extra)
        self.transport.on_frame(value)
        if counters.poses_rejected != before[0]:
            return True
        return value.arbitration_id not in self.ids[:2] or (counters.extra != before[1] and (
            "poses_before_open" not in counters.extra
            or counters.extra.get("poses_before_open") == before[1].get("poses_before_open")))


class ConfigTarget(Target):
    name = "config"

    def __init__(self) -> None:
        self.folder = tempfile.TemporaryDirectory(prefix="fuzz-config-")
        self.path = Path(self.folder.name) / "neurotrack.yaml"
        self.seeds = [(Path(__file__).resolve().parents[2] / "deploy" / "neurotrack.yaml"
                       ).read_text(), "loop:\n  rate_hz: 50\npath:\n  cruise_speed_mps: 1\n",
                      "link:\n  url: udpin:0.0.0.0:14550\n  gcs_url: udpin:0.0.0.0:14560\n"]

    def generate(self, rng: random.Random) -> str:
        return mutate_text(rng.choice(self.seeds), rng)

    def run(self, value: str) -> bool:
        self.path.write_text(value, encoding="utf-8", errors="surrogatepass")
        try:
            load_config(self.path)
        except ConfigError:
            return True
        return False

    def close(self) -> None:
        self.folder.cleanup()


class WaypointFileTarget(Target):
    name = "waypoint-files"

    def __init__(self) -> None:
        self.seeds: dict[str, list[str]] = {fmt: [] for fmt in FORMATS}
        for path in sorted(EXAMPLES.iterdir()):
            fmt = {".waypoints": "wpl", ".yaml": "yaml", ".csv": "csv", ".plan": "plan"}.get(
                path.suffix)
            if fmt in self.seeds:
                self.seeds[fmt].append(path.read_text())
        self.seeds = {fmt: texts for fmt, texts in self.seeds.items() if texts}

    def generate(self, rng: random.Random) -> tuple[str, str]:
        fmt = rng.choice(sorted(self.seeds))
        return fmt, mutate_text(rng.choice(self.seeds[fmt]), rng)

    def run(self, value: tuple[str, str]) -> bool:
        try:
            parse_text(value[1], value[0], "fuzz")
        except WaypointFileError:
            return True
        return False


class UrlTarget(Target):
    name = "url"
    seeds = ("udpin:0.0.0.0:14550", "udpout:127.0.0.1:14560", "tcp:127.0.0.1:5760",
             "tcpin:0.0.0.0:5760", "serial:/dev/ttyACM0:57600", "/dev/ttyUSB0,115200",
             "socketcan://can0", "virtual://bus", "udp_multicast://239.0.0.1")

    def generate(self, rng: random.Random) -> str:
        return mutate_text(rng.choice(self.seeds), rng)

    def run(self, value: str) -> bool:
        try:
            parse_link_url(value)
        except ValueError:
            return True
        return False


TARGETS: dict[str, Callable[[], Target]] = {
    t.name: t for t in (MavlinkAutopilotTarget, MavlinkGcsTarget, MissionServerTarget,
                        CanTarget, ConfigTarget, WaypointFileTarget, UrlTarget)
}


def fuzz(target: Target, inputs: int, seed: int, on_input: Callable[[], None] | None = None,
         ) -> tuple[int, list[tuple[Any, BaseException]], int, float]:
    """Run ``inputs`` generated inputs; (inputs, unhandled (input, exception), rejections,
    longest single input [s])."""
    rng = random.Random(seed)
    unhandled: list[tuple[Any, BaseException]] = []
    rejected, longest = 0, 0.0
    for _ in range(inputs):
        value = target.generate(rng)
        began = time.perf_counter()
        try:
            rejected += target.run(value)
        except Exception as exc:  # the finding: collected, reported with its input
            unhandled.append((value, exc))
        longest = max(longest, time.perf_counter() - began)
        if on_input is not None:
            on_input()
    return inputs, unhandled, rejected, longest
