"""The mission store survives a real process killed between write and rename."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

from neurotrack.service.mission.model import Mission, MissionItem
from neurotrack.service.mission.store import MissionStore


def _mission(north_m: float) -> Mission:
    items = (MissionItem(seq=0, frame=1, command=16, x=north_m, y=2.0),)
    return Mission(items=items, waypoints_enu=((2.0, north_m),), waypoint_seqs=(0,))


def test_a_process_killed_between_write_and_rename_leaves_the_old_file(tmp_path: Path) -> None:
    path = tmp_path / "mission.json"
    MissionStore(path).save(_mission(1.0))
    before = path.read_bytes()
    script = textwrap.dedent(f"""
        import os, signal
        from pathlib import Path
        from neurotrack.service.mission.store import MissionStore
        from neurotrack.service.mission.model import Mission, MissionItem
        store = MissionStore(Path({str(path)!r}),
                             before_rename=lambda _: os.kill(os.getpid(), signal.SIGKILL))
        store.save(Mission(items=(MissionItem(0, 1, 16, 7.0, 7.0),),
                           waypoints_enu=((7.0, 7.0),), waypoint_seqs=(0,)))
    """)
    proc = subprocess.run([sys.executable, "-c", script], timeout=60, check=False)
    assert proc.returncode == -9
    assert MissionStore(path).temp_path.exists()
    assert path.read_bytes() == before
