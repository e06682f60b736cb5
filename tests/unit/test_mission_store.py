"""The mission store: atomic replacement, clear errors on corrupt files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from neurotrack.service.mission.model import Mission, MissionItem
from neurotrack.service.mission.store import (
    MissionStore,
    MissionStoreError,
    encode_json,
    mission_to_dict,
)


def _mission(north_m: float) -> Mission:
    items = (
        MissionItem(seq=0, frame=0, command=16, x=47.39, y=8.54, z=488.0, current=1),
        MissionItem(seq=1, frame=1, command=16, x=north_m, y=2.0, param4=math.nan),
    )
    return Mission(items=items, waypoints_enu=((2.0, north_m),), waypoint_seqs=(1,), start_seq=1)


def test_absent_store_loads_as_none(tmp_path: Path) -> None:
    assert MissionStore(tmp_path / "missing" / "mission.json").load() is None


def test_saved_mission_loads_back_equal_including_nan_params(tmp_path: Path) -> None:
    store = MissionStore(tmp_path / "state" / "mission.json")
    store.save(_mission(5.0))
    loaded = store.load()
    assert loaded is not None
    assert math.isnan(loaded.items[1].param4)
    assert loaded.waypoints_enu == ((2.0, 5.0),)
    assert loaded.items[0] == _mission(5.0).items[0]
    assert not store.temp_path.exists()


class CrashError(Exception):
    pass


def test_failure_between_write_and_rename_leaves_the_old_file(tmp_path: Path) -> None:
    path = tmp_path / "mission.json"
    MissionStore(path).save(_mission(1.0))
    before = path.read_bytes()

    def crash(tmp: Path) -> None:
        assert json.loads(tmp.read_text())["waypoints_enu"] == [[2.0, 9.0]]  # fully written
        raise CrashError

    with pytest.raises(CrashError):
        MissionStore(path, before_rename=crash).save(_mission(9.0))
    assert path.read_bytes() == before
    loaded = MissionStore(path).load()
    assert loaded is not None
    assert loaded.waypoints_enu == ((2.0, 1.0),)
    MissionStore(path).save(_mission(3.0))  # the leftover temporary file is replaced
    assert not MissionStore(path).temp_path.exists()


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("{not json", "corrupt mission store"),
        ('{"format": "something-else"}', "not a neurotrack mission file"),
        ('{"format": "neurotrack-mission", "version": 99}', "unsupported version 99"),
    ],
)
def test_corrupt_store_file_raises_a_clear_error_naming_the_file(
    tmp_path: Path, text: str, problem: str
) -> None:
    path = tmp_path / "mission.json"
    path.write_text(text)
    with pytest.raises(MissionStoreError, match=problem) as info:
        MissionStore(path).load()
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    ("edit", "problem"),
    [
        (lambda d: d["items"][1].update(command=22), r"NAV_TAKEOFF \(22\) is not supported"),
        (lambda d: d["items"][1].update(seq=5), r"items\[1\].seq is 5"),
        (lambda d: d["items"][0].update(x=123.0), "latitude 123.0"),
        (lambda d: d["items"][1].pop("frame"), r"items\[1\] lacks frame"),
        (lambda d: d.update(waypoints_enu=[[1.0, "x"]]), "finite number"),
        (lambda d: d.update(start_seq=9), "start_seq 9"),
        (lambda d: d.update(waypoint_seqs=[]), "1 waypoints_enu but 0 waypoint_seqs"),
    ],
)
def test_hand_edited_store_with_a_bad_field_is_refused_naming_it(
    tmp_path: Path, edit: object, problem: str
) -> None:
    path = tmp_path / "mission.json"
    MissionStore(path).save(_mission(1.0))
    data = json.loads(path.read_text())
    edit(data)  # type: ignore[operator]
    path.write_text(json.dumps(data))
    with pytest.raises(MissionStoreError, match=problem):
        MissionStore(path).load()


def test_unwritable_store_raises_store_error_and_keeps_the_old_file(tmp_path: Path) -> None:
    path = tmp_path / "mission.json"
    MissionStore(path).save(_mission(1.0))
    MissionStore(path).temp_path.mkdir()  # the temporary file cannot be created
    with pytest.raises(MissionStoreError, match="cannot save"):
        MissionStore(path).save(_mission(2.0))
    loaded = MissionStore(path).load()
    assert loaded is not None
    assert loaded.waypoints_enu == ((2.0, 1.0),)


def test_the_store_s_chunked_json_is_byte_for_byte_json_dumps() -> None:
    # 450 items: lists longer than a chunk, in chunks of 200, 7 and 1 (NaN params too).
    items = tuple(MissionItem(seq=i, frame=1, command=16, x=float(i), y=-0.5 * i,
                              param4=math.nan if i % 3 else 0.0) for i in range(450))
    mission = Mission(items=items, waypoints_enu=tuple((-0.5 * i, float(i)) for i in range(1, 450)),
                      waypoint_seqs=tuple(range(1, 450)), start_seq=1)
    data = mission_to_dict(mission)
    for chunk in (200, 7, 1):
        assert encode_json(data, chunk) == json.dumps(data)
