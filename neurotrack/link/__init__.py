"""neurotrack.link: what both ends of a link must agree on, in one place.

The daemon (``neurotrack.service``) and the simulator (``neurotrack.sim``) meet
only over a link, as a companion computer and an autopilot do. Everything the
two ends must agree on lives here once and is imported by both, so it cannot
drift into two copies that disagree:

* :mod:`.clock`: the scaled (real or accelerated) monotonic clock and the fake
  clock of the unit tests.
* :mod:`.canframe`: the protected CAN frames over the DBC (cantools): layout checks,
  encode (non-finite or out-of-range values refused) and verify, the pose pair and
  the command; :mod:`.canlayout` the frame and signal names (no cantools import);
  :mod:`.e2e` the rolling counter and CRC-8 SAE J1850 (pure).
* :mod:`.signing`: the MAVLink 2 signing-key file rule (64 hex digits or exactly
  32 raw bytes, files capped at 1 KB).
* :mod:`.urls`: the one link-URL grammar (``udpin:``, ``udpout:``, ``tcp:``, ``tcpin:``,
  serial devices, ``can:``, ``memory:``; docs/LINKS.md), parsed once into a ``LinkUrl``.
* :mod:`.ardupilot`: ArduPilot Rover's facts: identities, the mode table (pymavlink's),
  GUIDED, the setpoint frame and type mask, and the stream-rate rule.
* :mod:`.geodesy`: latitude/longitude <-> local metres as ArduPilot's EKF frame has
  them (a sphere, in degE7 integers), for global mission items and GLOBAL_POSITION_INT.

Rules (``tests/unit/test_layering.py``): this package may do I/O (key files,
clocks) and import pymavlink, python-can and cantools; it never imports
``neurotrack.service`` or ``neurotrack.sim``, and the pure core (``neurotrack/*.py``)
never imports it.
"""
