# Settling on the paper's circle with a lagged, limited rover (issue 13 item 4; docs/PAPER.md,
# "Settling"): the rover of benchmarks/bench_tracking.py (lag k = 5 1/s, |v| <= 1.5 m/s,
# |dv/dt| <= 1 m/s^2, |w| <= 2 rad/s, |dw/dt| <= 4 rad/s^2), the paper's circle and start,
# dt = 0.01 s, 20 s. The tuned gains come from
#   neurotrack tune --missions paper_circle --starts 1 --lag-k 5 --max-speed 1.5 \
#     --max-accel 1 --max-yaw-rate 2 --max-yaw-accel 4 --rate 100 --pose-rate 100 \
#     --objective settle --samples 200 --rounds 3 \
#     --plot docs/figures/settle_tradeoff_paper_circle.png --json sets.json
# Run:  neurotrack simulate docs/scenarios/settling.yaml
- name: settle_backstepping_paper      # the paper's comparison gains (eq 26)
  dt: 0.01
  duration: 20
  start: [0, -0.6, 0]
  reference: {type: circle, center: [0, 0], radius: 1, speed: 1.0, start_angle: 0, direction: ccw}
  controller: {type: backstepping, c1: 10, c2: 2, c3: 4, tau: 0.05}
  rover: {lag_k: 5, max_speed: 1.5, max_accel: 1.0, max_yaw_rate: 2.0, max_yaw_accel: 4.0}

- name: settle_neural_paper            # the paper's circle gains
  dt: 0.01
  duration: 20
  start: [0, -0.6, 0]
  reference: {type: circle, center: [0, 0], radius: 1, speed: 1.0, start_angle: 0, direction: ccw}
  controller: {type: neural, A: 5, B: 3, D: 3, k2: 2, k3: 4, tau: 0.05}
  rover: {lag_k: 5, max_speed: 1.5, max_accel: 1.0, max_yaw_rate: 2.0, max_yaw_accel: 4.0}

- name: settle_neural_tuned            # tune's best: commands within both rover limits
  dt: 0.01
  duration: 20
  start: [0, -0.6, 0]
  reference: {type: circle, center: [0, 0], radius: 1, speed: 1.0, start_angle: 0, direction: ccw}
  controller: {type: neural, A: 1.55, B: 0.726, D: 0.726, k2: 3.03, k3: 1.83, tau: 1.6}
  rover: {lag_k: 5, max_speed: 1.5, max_accel: 1.0, max_yaw_rate: 2.0, max_yaw_accel: 4.0}

- name: settle_neural_bounded_tuned    # tune's best of the bounded-turn kind, same limits
  dt: 0.01
  duration: 20
  start: [0, -0.6, 0]
  reference: {type: circle, center: [0, 0], radius: 1, speed: 1.0, start_angle: 0, direction: ccw}
  controller: {type: neural_bounded, A: 0.732, B: 0.354, D: 0.354, k2: 7.43, k3: 3.97, Aw: 11.4,
               Bw: 1.76, tau: 1.7}
  rover: {lag_k: 5, max_speed: 1.5, max_accel: 1.0, max_yaw_rate: 2.0, max_yaw_accel: 4.0}

- name: settle_neural_fast             # the fastest with |dv/dt| <= 1 (w may change faster)
  dt: 0.01
  duration: 20
  start: [0, -0.6, 0]
  reference: {type: circle, center: [0, 0], radius: 1, speed: 1.0, start_angle: 0, direction: ccw}
  controller: {type: neural, A: 5.25, B: 1.07, D: 1.07, k2: 4.17, k3: 2.97, tau: 0.143}
  rover: {lag_k: 5, max_speed: 1.5, max_accel: 1.0, max_yaw_rate: 2.0, max_yaw_accel: 4.0}

- name: settle_backstepping_fastest    # the sweep's fastest backstepping (a v jump from rest)
  dt: 0.01
  duration: 20
  start: [0, -0.6, 0]
  reference: {type: circle, center: [0, 0], radius: 1, speed: 1.0, start_angle: 0, direction: ccw}
  controller: {type: backstepping, c1: 0.913, c2: 3.67, c3: 3.14, tau: 1.2}
  rover: {lag_k: 5, max_speed: 1.5, max_accel: 1.0, max_yaw_rate: 2.0, max_yaw_accel: 4.0}
