"""STATUSTEXT chunks reassemble into whole texts, and partial texts are marked."""

from __future__ import annotations

import pytest
from neurotrack.service.mavlink.statustext import GAP, StatustextAssembler

AP = (1, 1)
FIRST = "Ignoring SET_POSITION_TARGET_LOCAL_NED; set ACC_IG"  # exactly 50 characters


def test_the_ardupilot_acc_ignore_warning_reassembles_from_its_two_chunks() -> None:
    assert len(FIRST) == 50
    assembler = StatustextAssembler()
    assert assembler.add(AP, 4, FIRST, 7, 0, now=0.0) is None
    text = assembler.add(AP, 4, "NORE in mask", 7, 1, now=0.01)
    assert text is not None
    assert text.text == "Ignoring SET_POSITION_TARGET_LOCAL_NED; set ACC_IGNORE in mask"
    assert (text.severity, text.source, text.complete) == (4, AP, True)
    assert assembler.pending == 0


def test_an_unchunked_text_passes_through_without_its_nul_padding() -> None:
    text = StatustextAssembler().add(AP, 6, b"EKF3 IMU0 origin set\x00\x00\x00", 0, 0, now=0.0)
    assert text is not None
    assert text.text == "EKF3 IMU0 origin set"


def test_texts_from_two_senders_with_the_same_id_do_not_mix() -> None:
    assembler = StatustextAssembler()
    assembler.add((1, 1), 6, "A" * 50, 3, 0, now=0.0)
    assembler.add((2, 1), 6, "B" * 50, 3, 0, now=0.0)
    b = assembler.add((2, 1), 6, "b", 3, 1, now=0.0)
    a = assembler.add((1, 1), 6, "a", 3, 1, now=0.0)
    assert a is not None
    assert b is not None
    assert (a.text, b.text) == ("A" * 50 + "a", "B" * 50 + "b")


def test_a_text_whose_last_chunk_is_lost_is_released_after_the_timeout_marked_partial() -> None:
    assembler = StatustextAssembler(timeout_s=2.0)
    assembler.add(AP, 4, FIRST, 9, 0, now=10.0)
    assert assembler.poll(now=11.9) == []
    [text] = assembler.poll(now=12.0)
    assert text.text == FIRST + GAP
    assert not text.complete


def test_a_missing_middle_chunk_is_shown_as_a_gap() -> None:
    assembler = StatustextAssembler()
    assembler.add(AP, 4, "x" * 50, 5, 0, now=0.0)
    text = assembler.add(AP, 4, "end", 5, 2, now=0.0)
    assert text is not None
    assert text.text == "x" * 50 + GAP + "end"
    assert not text.complete


def test_an_id_reused_for_a_new_text_starts_over() -> None:
    assembler = StatustextAssembler()
    assembler.add(AP, 4, "o" * 50, 1, 0, now=0.0)  # its end was lost
    assembler.add(AP, 4, "n" * 50, 1, 0, now=0.5)  # same id, chunk 0 again: a new text
    text = assembler.add(AP, 4, "ew", 1, 1, now=0.5)
    assert text is not None
    assert text.text == "n" * 50 + "ew"


def test_a_sender_cannot_make_a_text_grow_without_bound() -> None:
    assembler = StatustextAssembler()
    results = [assembler.add(AP, 6, "z" * 50, 2, seq, now=0.0) for seq in range(200)]
    released = [r for r in results if r is not None]
    assert released
    assert all(len(r.text) <= 64 * 50 for r in released)
    assert assembler.pending <= 1


@pytest.mark.parametrize("timeout_s", [0.0, -1.0])
def test_a_bad_timeout_is_refused(timeout_s: float) -> None:
    with pytest.raises(ValueError, match="timeout_s"):
        StatustextAssembler(timeout_s=timeout_s)


def test_unfinished_texts_under_ever_new_ids_cannot_fill_memory() -> None:
    # A stranger's flood: first chunks (50 bytes, so never final) under 10 000 ids
    # from many sources, faster than the timeout releases them.
    from neurotrack.service.mavlink.statustext import MAX_PENDING

    assembler = StatustextAssembler()
    for n in range(10_000):
        assert assembler.add((200, n % 256), 6, b"x" * 50, 1 + n % 65535, 0, now=0.0) is None
    assert assembler.pending == MAX_PENDING
    assert assembler.dropped == 10_000 - MAX_PENDING
    # A real chunked text still assembles.
    assert assembler.add((1, 1), 6, b"a" * 50, 7, 0, now=0.0) is None
    text = assembler.add((1, 1), 6, b"end", 7, 1, now=0.0)
    assert text is not None
    assert text.text == "a" * 50 + "end"
