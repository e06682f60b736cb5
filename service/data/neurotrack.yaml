# SPDX-License-Identifier: MIT
# neurotrack daemon configuration (/etc/neurotrack/neurotrack.yaml).
#
# Every key is shown with its built-in default (controller.k2 and k3 excepted: see
# there); delete what you do not change.
# `neurotrack config --defaults` prints this file; `neurotrack config check FILE`
# validates yours. The file is read with yaml.safe_load and validated at start-up:
# any problem (unknown key, wrong type, value out of range, bad URL) is reported
# with its dotted key and `neurotrack run` exits with status 2 before opening any link.
# Command-line flags (--link, --gcs, --rate, --state-dir, --auto-engage,
# --speedup) override the matching keys. Units are in the key names.

link:
  # The autopilot link (the grammar: docs/LINKS.md). A MAVLink URL: udpin:HOST:PORT,
  # udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, /dev/ttyACM0,57600 (or
  # serial:/dev/ttyACM0:57600; 115200 baud if none is given); or a CAN bus:
  # can:INTERFACE:CHANNEL (can:socketcan:can0, can:virtual:ch0).
  url: udpin:127.0.0.1:14550
  # A second MAVLink endpoint for ground-station tools and `neurotrack upload /
  # mission / status` (missions and telemetry). null disables it.
  gcs_url: udpin:127.0.0.1:14560
  # Our MAVLink identity: system id and component id (191 = ONBOARD_COMPUTER).
  system_id: 1
  component_id: 191
  # The only autopilot we trust: poses and heartbeats from anyone else are ignored.
  autopilot_system: 1
  autopilot_component: 1
  # LOCAL_POSITION_NED / ATTITUDE rate asked of the autopilot first [Hz], at most 50.
  # ArduPilot denies intervals under 1250 // SCHED_LOOP_RATE ms: above 40 Hz with
  # Rover's default SCHED_LOOP_RATE of 50. The daemon then steps down 40, 25, 20,
  # 10 Hz and logs the rate granted (event=stream_rate_granted; docs/ARDUPILOT.md).
  stream_rate_hz: 50.0
  # NAMED_VALUE_FLOAT telemetry rate on both links [Hz].
  telemetry_rate_hz: 2.0
  # MAVLink 2 signing key file (64 hex characters = 32 bytes), or null for none.
  # With a key, unsigned or badly signed messages are dropped and counted.
  signing_key_path: null
  # false: the operator selects GUIDED and arms; the daemon only streams setpoints.
  # true: the daemon sets GUIDED and arms itself after a mission upload, and after an
  # autopilot reboot that interrupted a mission it was driving; never at start-up,
  # and never after a pilot's mode change.
  auto_engage: false

can:
  # Used only when link.url is can:...; names must exist in the DBC.
  dbc_path: null            # null: the packaged default (deploy/rover.dbc)
  bitrate: null             # [bit/s] for interfaces that need one; null: interface default
  pose_xy_frame: POSE_XY
  pose_theta_frame: POSE_THETA
  command_frame: VEL_CMD
  x_signal: x_m
  y_signal: y_m
  theta_signal: theta_rad
  v_signal: v_mps
  w_signal: w_rad_s
  enable_signal: enable
  counter_signal: counter
  crc_signal: crc

loop:
  # Control rate [Hz], 10 to 200.
  rate_hz: 50.0
  # Clock speed-up for SITL only (>= 1); refused unless every link is loopback/virtual.
  speedup: 1.0

# The controller gains and the limits and path settings below are also MAVLink
# parameters of the daemon (1/191: CTRL_*, LIM_*, PATH_*; docs/MAVLINK.md). Values set
# from a ground station are kept in <state_dir>/params.json and win over this file.
controller:
  # neural (the paper's eqs 9-11) | neural_bounded (eq 11 through a second shunting
  # neuron: |w - wd| <= b_w always, no jump in w; docs/PAPER.md) | backstepping (eq 26)
  # | pure_pursuit.
  type: neural
  # Gains of the chosen type only (another type's gain is an error); omitted ones
  # take their defaults: the paper's straight-line run (a 5, b = d 3, k2 5, k3 2),
  # except k2 and k3 shown here, 10 and 3, not 5 and 2: in a corner a rover that turns
  # less than commanded (ArduPilot's SITL car) runs wide by about that shortfall over
  # k2 x speed, and k3 keeps the stiffer lateral loop damped (docs/ARDUPILOT.md, "Corners").
  # neural: a (A) [1/s], b (B) and d (D) [m/s] (b must equal d), k2, k3, tau_s [s].
  # neural_bounded: the neural gains plus a_w (Aw) [1/s] and b_w (Bw) [rad/s], the turn
  #   neuron's rate and bound (defaults 10, 10; keep a_w * k3 > k2 * cruise speed, and
  #   b_w at most limits.max_yaw_rate_rad_s). `neurotrack tune` prints this section
  #   for a rover's limits.
  # backstepping: c1, c2, c3, tau_s.  pure_pursuit: lookahead_m [m], tau_s.
  a: 5.0
  b: 3.0
  d: 3.0
  k2: 10.0
  k3: 3.0
  # The tracker's own start-up ramp [s] (on vd and wd, from each engagement). 0: the
  # path's start_tau_s below is the one start-up ramp; a value here stacks a second
  # one and delays the first motion (docs/ARDUPILOT.md, "The start").
  tau_s: 0.0

limits:
  # The rover's limits. Every command leaving the daemon is clamped to them, and
  # while tracking its change per tick is limited by the accelerations (speeding up,
  # by path.max_accel_mps2 if that is lower: faster is the tracker catching up, and
  # ArduPilot's SITL car turned it into a 0.75 m/s^2 start; docs/ARDUPILOT.md).
  max_speed_mps: 1.0
  max_accel_mps2: 1.0
  max_yaw_rate_rad_s: 1.5
  max_yaw_accel_rad_s2: 3.0
  # How long the vehicle's speed trails a change of its command [s]. The command
  # leads the reference's deceleration by it (it is given the reference's slowing
  # over the next speed_lag_s, and 0 once the reference will be at rest within it),
  # so a stop ends at its waypoint, not that far past (ArduPilot's SITL rovers:
  # 0.35-0.45 s, and the SITL car then coasts under ATC_STOP_SPEED; docs/ARDUPILOT.md,
  # "The stop"). 0: no lead. An overrun is not driven back: a rover facing along its
  # path is never commanded in reverse.
  speed_lag_s: 0.4
  # Can the vehicle turn in place? auto: the daemon reads the autopilot's
  # SERVO1_FUNCTION and SERVO3_FUNCTION (PARAM_REQUEST_READ) and logs
  # event=steering_detected: left/right throttles (73/74) = skid, a steering servo
  # (26) = car; unanswered (CAN, other autopilots): planned as a car. car: a path
  # that starts off the rover's heading leaves it along a forward arc of
  # path.turn_radius_m (S-shaped, back onto the first leg); skid: the same turn at
  # 0.1 m radius, nearly in place. (docs/ARDUPILOT.md, "The start".)
  steering: auto

path:
  # How mission waypoints become a smooth, timed reference.
  cruise_speed_mps: 0.8          # <= limits.max_speed_mps
  max_accel_mps2: 0.5
  max_lateral_accel_mps2: 0.5
  max_yaw_rate_rad_s: 0.8        # <= limits.max_yaw_rate_rad_s
  turn_radius_m: 1.3             # corner radius [m]; null: the tightest at cruise speed.
                                 # Wider than the vehicle's turning radius (ArduPilot's
                                 # SITL car: ~0.9 m; docs/ARDUPILOT.md, "Corners")
  skid_turn_radius_m: 0.5        # the corner radius for a skid (limits.steering, or as
                                 # detected): it turns in place, so its corners can be
                                 # tighter and stray less (ArduPilot's SITL skid: 0.05 m
                                 # cross-track RMS on a square at 0.5 m, 0.11 at 1.0;
                                 # docs/ARDUPILOT.md, "Corners"); null: turn_radius_m
  swerve_yaw_rate_rad_s: 0.04    # > 0: a corner passes through its waypoint: the path
                                 # swerves out a little before and after the turn, at
                                 # this yaw rate at most. 0: the corner is rounded inside
                                 # the waypoint (a 90° corner misses it by ~0.44 x radius)
  pass_through_max_speed_mps: 1.8  # a car's corners pass through their waypoints on
                                 # paths up to this speed, and are rounded inside on
                                 # faster ones (ArduPilot's SITL car at 2.0 m/s: 0.079 m
                                 # cross-track RMS against AUTO's 0.169, worst miss
                                 # 0.62 m against 0.69; passing through: 0.186 m; at
                                 # 1.5 m/s rounding halves the cross-track but misses
                                 # by 0.57 m, AUTO 0.30: docs/ARDUPILOT.md, "Corners").
                                 # A skid's always pass through. null: at any speed
  start_tau_s: 0.5               # start-up ramp time constant [s]; 0 = none
  arrival_tolerance_m: 0.3       # distance to the last waypoint that counts as arrived
  reverse_start: true            # a car (or unknown steering) whose first waypoint is
                                 # over 100° off its heading backs up along a 1.2 m arc
                                 # at <= 0.4 m/s first, then rejoins the first leg
                                 # (a three-point turn); false: it loops forward ahead
                                 # of itself (docs/ARDUPILOT.md, "The start")
  max_lead_m: 1.0                # the reference waits when it leads the rover by this
                                 # The reference brakes to stop within this lead, which
                                 # caps its speed at sqrt(1.6 max_accel (max_lead - 0.2)):
                                 # a cruise above that is refused at load, naming the
                                 # max_lead_m that reaches it (2.0 m/s at 0.5 m/s^2: 5.2).

safety:
  # A pose older than this is stale: decelerate to zero and hold until it returns.
  pose_timeout_s: 0.3
  # A jump between pose samples beyond this (plus top speed times the gap) is
  # rejected, counted and treated as no pose.
  max_pose_jump_m: 1.0
  # After this long without an accepted pose the next finite one is a new anchor.
  reanchor_after_s: 3.0
  # Further than this from the path: stop and report instead of chasing it.
  abort_distance_m: 3.0
  # No heartbeat for this long: the vehicle is gone; stop commanding motion.
  vehicle_timeout_s: 3.0

mission:
  # What a (re)started daemon does with the stored mission. It never moves the rover
  # until the operator engages after start-up (selects GUIDED, or arms in GUIDED; or a
  # mission upload with link.auto_engage), even if the vehicle was left GUIDED and armed.
  # Then: hold = the stored mission waits for a mission command (an upload, or setting
  # its current item); resume = it continues from the nearest point of the leg it was
  # on, from rest; restart = it starts again from its first waypoint. (Like ArduPilot's
  # MIS_RESTART; docs/DAEMON.md, "Engage and restart rules".)
  on_start: hold
  # Which mission the daemon drives. daemon = the one uploaded to the daemon itself
  # (component 1/191: neurotrack upload, MAVProxy --target-component 191); autopilot =
  # the autopilot's own mission (1/1), uploaded as usual from QGroundControl, Mission
  # Planner or MAVProxy `wp load`, downloaded and followed by the daemon (changes seen
  # within 5 s; MAVLink links only). The default is daemon: the companion drives only
  # what was given to it, never a mission left in the autopilot for AUTO
  # (docs/MISSIONS.md, "Following the autopilot's mission").
  source: daemon

storage:
  # Mission store (mission.json) and run logs (runs/run-<UTC>.csv). Left unset, it
  # is $STATE_DIRECTORY, which systemd sets from the unit's StateDirectory=neurotrack
  # (/var/lib/neurotrack), else $XDG_STATE_HOME/neurotrack (~/.local/state/neurotrack).
  # state_dir: /var/lib/neurotrack
  # Write the run log (pose, reference, error, command, timing): every tick while the
  # rover is commanded, one row a second at rest; flushed every second and on every
  # state change.
  run_log: true
  # A run log file is closed and a new one begun at this size [MB]; closed files are
  # gzip-compressed and the oldest deleted so that runs/ (the file being written
  # included) stays under run_logs_keep_mb [MB], at least twice run_log_max_mb.
  # (docs/DAEMON.md, "Run logs", has what the defaults hold.)
  run_log_max_mb: 16.0
  run_logs_keep_mb: 180.0
  # debug | info | warning | error (key=value lines on stderr / the journal).
  log_level: info
