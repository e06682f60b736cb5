"""The names of the CAN frames and signals that carry the pose and the command (pure).

One definition for the places that need them: the daemon's config section
(``service.config.CanConfig``), the shared frame code (``neurotrack.link.canframe.
CanLayout``, names plus the DBC) and the simulated rover. It has no cantools import,
so the config (read by every daemon, CAN or not) does not load cantools. The defaults
are the names in the packaged DBC (``neurotrack/data/rover.dbc``, linked from
``deploy/rover.dbc``); other hardware names its own in the config. Whether a DBC
really carries these frames and signals is checked where the DBC is loaded.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class CanSignalNames:
    """Which DBC frames and signals carry the pose and the command (defaults: rover.dbc).

    Attributes:
        pose_xy_frame: frame with the position (x east [m], y north [m]).
        pose_theta_frame: frame with the heading [rad, CCW from east].
        command_frame: frame the daemon sends (v [m/s], w [rad/s], enable).
        x_signal, y_signal, theta_signal: pose signals.
        v_signal, w_signal, enable_signal: command signals.
        counter_signal: the 4-bit rolling counter, in every frame.
        crc_signal: the CRC-8 byte, in every frame (a whole byte).
    """

    pose_xy_frame: str = "POSE_XY"
    pose_theta_frame: str = "POSE_THETA"
    command_frame: str = "VEL_CMD"
    x_signal: str = "x_m"
    y_signal: str = "y_m"
    theta_signal: str = "theta_rad"
    v_signal: str = "v_mps"
    w_signal: str = "w_rad_s"
    enable_signal: str = "enable"
    counter_signal: str = "counter"
    crc_signal: str = "crc"
