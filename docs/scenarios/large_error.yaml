# "Arbitrarily large tracking errors": the paper's straight line, the robot starting
# 100 m away, heading 90 deg off the bearing to the desired point. The neural speed
# command is bounded by B + vd whatever the error (eqs 9, 10); eq 26's c1 eD term is
# not; neither law bounds w (k2 vd eL). neural_bounded's turn neuron does:
# |w - wd| <= Bw. See docs/PAPER.md.
#   neurotrack simulate docs/scenarios/large_error.yaml
- name: large_error_neural
  dt: 0.01
  duration: 120
  start: [-60, -75, 2.5]
  reference: {type: line, start: [0, 5, 0], speed: 1.0}
  controller: {type: neural, A: 5, B: 3, D: 3, k2: 5, k3: 2, tau: 0.5}
  rover: {ideal: true}

- name: large_error_neural_bounded
  dt: 0.01
  duration: 120
  start: [-60, -75, 2.5]
  reference: {type: line, start: [0, 5, 0], speed: 1.0}
  controller: {type: neural_bounded, A: 5, B: 3, D: 3, k2: 5, k3: 2, Aw: 10, Bw: 10, tau: 0.5}
  rover: {ideal: true}

- name: large_error_backstepping
  dt: 0.01
  duration: 120
  start: [-60, -75, 2.5]
  reference: {type: line, start: [0, 5, 0], speed: 1.0}
  controller: {type: backstepping, c1: 10, c2: 5, c3: 2, tau: 0.5}
  rover: {ideal: true}

# The same on a rover with limits (what a real vehicle does with those commands).
- name: large_error_neural_limited
  dt: 0.01
  duration: 120
  start: [-60, -75, 2.5]
  reference: {type: line, start: [0, 5, 0], speed: 1.0}
  controller: {type: neural, A: 5, B: 3, D: 3, k2: 5, k3: 2, tau: 0.5}
  rover: {lag_k: 5, max_speed: 2.0, max_accel: 1.0, max_yaw_rate: 2.0, max_yaw_accel: 4.0}

- name: large_error_backstepping_limited
  dt: 0.01
  duration: 120
  start: [-60, -75, 2.5]
  reference: {type: line, start: [0, 5, 0], speed: 1.0}
  controller: {type: backstepping, c1: 10, c2: 5, c3: 2, tau: 0.5}
  rover: {lag_k: 5, max_speed: 2.0, max_accel: 1.0, max_yaw_rate: 2.0, max_yaw_accel: 4.0}

- name: large_error_neural_bounded_limited
  dt: 0.01
  duration: 120
  start: [-60, -75, 2.5]
  reference: {type: line, start: [0, 5, 0], speed: 1.0}
  controller: {type: neural_bounded, A: 5, B: 3, D: 3, k2: 5, k3: 2, Aw: 10, Bw: 10, tau: 0.5}
  rover: {lag_k: 5, max_speed: 2.0, max_accel: 1.0, max_yaw_rate: 2.0, max_yaw_accel: 4.0}

# The same with the turn bound matched to this rover's yaw-rate limit (Bw = 2 rad/s):
# a bound above what the rover can turn winds the turn neuron up (docs/PAPER.md).
- name: large_error_neural_bounded_matched
  dt: 0.01
  duration: 120
  start: [-60, -75, 2.5]
  reference: {type: line, start: [0, 5, 0], speed: 1.0}
  controller: {type: neural_bounded, A: 5, B: 3, D: 3, k2: 5, k3: 2, Aw: 10, Bw: 2, tau: 0.5}
  rover: {lag_k: 5, max_speed: 2.0, max_accel: 1.0, max_yaw_rate: 2.0, max_yaw_accel: 4.0}
