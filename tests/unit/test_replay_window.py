"""MAVLink 2 signing replay window: signature first, one window per key, persisted.

Frames are signed by pymavlink itself (the sender's side), so the window is checked
against the real wire format, not our own encoder.
"""

from __future__ import annotations

from pathlib import Path

from neurotrack.service.mavlink.replay import (
    MAX_STREAMS,
    NEW_STREAM_WINDOW,
    ReplayWindow,
    signing_timestamp,
)
from pymavlink.dialects.v20 import ardupilotmega as mav

KEY = bytes(range(32))
WRONG = bytes(range(1, 33))
NOW_S = 1_800_000_000.0  # a fixed wall clock (2027)


class Sender:
    """A signing MAVLink 2 sender (sysid/compid, link id, timestamp it signs with)."""

    def __init__(self, key: bytes, sysid: int = 1, compid: int = 1, link_id: int = 0,
                 timestamp: int | None = None) -> None:
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.signing.secret_key = key
        self.mav.signing.sign_outgoing = True
        self.mav.signing.link_id = link_id
        self.mav.signing.timestamp = (signing_timestamp(NOW_S) if timestamp is None
                                      else timestamp)

    def frame(self) -> bytes:
        return bytes(mav.MAVLink_heartbeat_message(10, 3, 0, 0, 0, 3).pack(self.mav))


def window() -> ReplayWindow:
    return ReplayWindow(KEY, wall_clock=lambda: NOW_S)


def test_forged_frames_with_the_largest_timestamp_do_not_lock_out_the_real_sender() -> None:
    # Finding 2: 256 wrong-key frames, timestamp 2^48 - 1, one per link id, as 1/1.
    w = window()
    for link_id in range(256):
        forged = Sender(WRONG, 1, 1, link_id, timestamp=2**48 - 2).frame()
        assert not w.verify(forged, 1, 1)
    for link_id in (0, 7, 255):
        assert w.verify(Sender(KEY, 1, 1, link_id).frame(), 1, 1)
    assert w.timestamp < 2**48 - 2  # our own clock was not dragged forward either


def test_a_frame_is_accepted_once_and_its_replay_refused() -> None:
    w = window()
    frame = Sender(KEY).frame()
    assert w.verify(frame, 1, 1)
    assert not w.verify(frame, 1, 1)


def test_a_frame_with_one_flipped_bit_is_refused() -> None:
    frame = bytearray(Sender(KEY).frame())
    frame[12] ^= 0x01
    assert not window().verify(frame, 1, 1)


def test_a_new_stream_more_than_a_minute_behind_our_clock_is_refused() -> None:
    now = signing_timestamp(NOW_S)
    assert not window().verify(Sender(KEY, timestamp=now - NEW_STREAM_WINDOW - 10).frame(), 1, 1)
    assert window().verify(Sender(KEY, timestamp=now - NEW_STREAM_WINDOW + 10).frame(), 1, 1)


def test_after_a_restart_nothing_accepted_before_it_is_accepted_again(tmp_path: Path) -> None:
    # Finding 3: a captured signed frame replayed 6.5 s after capture, after a restart.
    before = window()
    sender = Sender(KEY, 255, 190, 3)
    captured = sender.frame()
    assert before.verify(captured, 255, 190)
    assert before.verify(sender.frame(), 255, 190)
    before.save(tmp_path / "signing.json")
    after = ReplayWindow(KEY, wall_clock=lambda: NOW_S + 6.5)
    assert after.load(tmp_path / "signing.json")
    assert not after.verify(captured, 255, 190)
    assert after.verify(sender.frame(), 255, 190)  # the live sender goes on
    assert after.timestamp >= before.timestamp


def test_our_timestamp_never_goes_back_across_a_restart_with_a_slow_clock(
        tmp_path: Path) -> None:
    w = window()
    w.note_sent(signing_timestamp(NOW_S) + 500_000)  # we signed ahead of the wall clock
    w.save(tmp_path / "signing.json")
    slow = ReplayWindow(KEY, wall_clock=lambda: NOW_S - 3600.0)  # RTC lost an hour
    assert slow.load(tmp_path / "signing.json")
    assert slow.timestamp >= signing_timestamp(NOW_S) + 500_000


def test_an_unusable_state_file_is_ignored(tmp_path: Path) -> None:
    path = tmp_path / "signing.json"
    for content in (b"", b"{", b'{"timestamp": "x"}', b"\0" * 300_000, b"[1, 2]"):
        path.write_bytes(content)
        assert not window().load(path)
    assert not window().load(tmp_path / "missing.json")


def test_the_stream_table_is_bounded_least_recently_heard_first() -> None:
    w = window()
    stamp = signing_timestamp(NOW_S)
    for sysid in range(1, 6):
        for compid in range(1, MAX_STREAMS // 5 + 2):
            assert w.verify(Sender(KEY, sysid, compid, timestamp=stamp).frame(), sysid, compid)
    assert w.last_timestamp((0, 1, 1)) is None  # the first heard is gone
    assert w.last_timestamp((0, 5, MAX_STREAMS // 5 + 1)) == stamp
