"""The control steps' settings, read from the configuration in one place.

The daemon builds its control loop from these at start-up
(:func:`~neurotrack.service.daemon.build_control`) and again, piece by piece, when a
parameter changes while it runs (:mod:`neurotrack.service.live_params`), so a
setting means the same whichever way it arrived.
"""

from __future__ import annotations

from neurotrack.controllers import Tracker, make_tracker
from neurotrack.rover import RoverLimits
from neurotrack.waypoints import PathLimits

from ..config import Config
from .safety import SafetyParams

__all__ = ["path_limits_of", "rover_limits_of", "safety_params_of", "tracker_of"]


def path_limits_of(config: Config) -> PathLimits:
    """How the config's ``path`` section shapes waypoints into a path."""
    path = config.path
    return PathLimits(
        cruise_speed_mps=path.cruise_speed_mps, max_accel_mps2=path.max_accel_mps2,
        max_lateral_accel_mps2=path.max_lateral_accel_mps2,
        max_yaw_rate_rad_s=path.max_yaw_rate_rad_s, turn_radius_m=path.turn_radius_m,
        start_tau_s=path.start_tau_s, arrival_tolerance_m=path.arrival_tolerance_m,
        swerve_yaw_rate_rad_s=path.swerve_yaw_rate_rad_s,
        skid_turn_radius_m=path.skid_turn_radius_m,
        pass_through_max_speed_mps=path.pass_through_max_speed_mps)


def rover_limits_of(config: Config) -> RoverLimits:
    """The rover's limits every command is clamped to (config ``limits``)."""
    lim = config.limits
    return RoverLimits(lim.max_speed_mps, lim.max_accel_mps2, lim.max_yaw_rate_rad_s,
                       lim.max_yaw_accel_rad_s2)


def safety_params_of(config: Config) -> SafetyParams:
    """The pose gate's and the state machine's limits (config ``safety``, top speed)."""
    safety = config.safety
    return SafetyParams(
        pose_timeout_s=safety.pose_timeout_s, max_pose_jump_m=safety.max_pose_jump_m,
        max_speed_mps=config.limits.max_speed_mps, reanchor_after_s=safety.reanchor_after_s,
        vehicle_timeout_s=safety.vehicle_timeout_s, abort_distance_m=safety.abort_distance_m)


def tracker_of(config: Config) -> Tracker:
    """The configured tracker with its gains."""
    return make_tracker(config.controller.type, **config.controller.gains_dict())
