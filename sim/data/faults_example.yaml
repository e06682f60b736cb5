# Example fault script for `neurotrack sim --faults FILE` (times in simulated seconds).
# Every fault the simulator knows, once; see docs/SIMULATOR.md for what each does.
faults:
  - {fault: pose_dropout,   at_s: 20.0, duration_s: 1.5}
  - {fault: pose_freeze,    at_s: 25.0, duration_s: 2.0}
  - {fault: burst_loss,     at_s: 30.0, duration_s: 2.0, probability: 0.7}
  - {fault: latency_spike,  at_s: 40.0, duration_s: 3.0, latency_s: 0.3}
  - {fault: pose_jump,      at_s: 50.0, duration_s: 1.0, dx_m: 2.0, dy_m: -1.0}
  - {fault: wheel_slip,     at_s: 60.0, duration_s: 5.0, factor: 0.7}
  - {fault: corrupt_frames, at_s: 70.0, duration_s: 1.0, probability: 0.5}
  - {fault: mode_change,    at_s: 80.0, mode: MANUAL}
  - {fault: reboot,         at_s: 90.0, downtime_s: 2.0}
