"""The corner radius the daemon plans in tests whose missions have 3-5 m legs.

The stock car corner (``path.turn_radius_m`` 1.3 m, the daemon's plan when it does
not know the steering kind, as on our simulator and on CAN) passes through its
waypoint only on legs of about 10 m or more: the swerve out needs that room. On
shorter legs it is the plain fillet, 0.44 R = 0.57 m inside the waypoint by design
(``neurotrack.path_corners``; docs/ARDUPILOT.md, "Corners"). Our simulator's rover is a
small skid that turns at 2 rad/s, and these tests are about the links, the mission
protocol and the daemon's rules, not the corner shape (``tests/unit/test_path_corners.py``
and the ArduPilot tier hold that), so they plan the 0.7 m corners they were written
for: 0.31 m inside a 90 degree corner's waypoint.
"""

from __future__ import annotations

SMALL_MISSION_TURN_RADIUS_M = 0.7
#: For ``neurotrack run --config``: a YAML document with just that key.
SMALL_MISSION_CONFIG = f"path:\n  turn_radius_m: {SMALL_MISSION_TURN_RADIUS_M}\n"
#: For ``load_config(None, overrides)``.
SMALL_MISSION_EDITS: dict[str, object] = {"path.turn_radius_m": SMALL_MISSION_TURN_RADIUS_M}
