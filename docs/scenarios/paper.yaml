# The paper's section 3 (Yuan, Yang and Mittal), as `neurotrack simulate` scenarios.
# Commands are applied directly to the robot (rover: ideal), as in the paper's figures.
#   neurotrack simulate docs/scenarios/paper.yaml
# The circle's desired start is read as the point (1, 0) of x^2 + y^2 = 1 with the
# tangent heading pi/2 (the paper prints "(1, 0, 0)", which is not tangent to that
# circle); docs/PAPER.md compares this with the other reading (circle_from_pose below).
- name: straight
  dt: 0.01
  duration: 10
  start: [0, 3.2, 0]
  reference: {type: line, start: [0, 5, 0], speed: 1.0}
  controller: {type: neural, A: 5, B: 3, D: 3, k2: 5, k3: 2, tau: 0.5}
  rover: {ideal: true}

- name: circle
  dt: 0.01
  duration: 10
  start: [0, -0.6, 0]
  reference: {type: circle, center: [0, 0], radius: 1, speed: 1.0, start_angle: 0, direction: ccw}
  controller: {type: neural, A: 5, B: 3, D: 3, k2: 2, k3: 4, tau: 0.05}
  rover: {ideal: true}

- name: circle_backstepping
  dt: 0.01
  duration: 10
  start: [0, -0.6, 0]
  reference: {type: circle, center: [0, 0], radius: 1, speed: 1.0, start_angle: 0, direction: ccw}
  controller: {type: backstepping, c1: 10, c2: 2, c3: 4, tau: 0.05}
  rover: {ideal: true}

# The other reading: a desired cart leaving the pose (1, 0, 0) at v = w = 1 traces the
# unit circle centred on (1, 1), not x^2 + y^2 = 1.
- name: circle_from_pose
  dt: 0.01
  duration: 10
  start: [0, -0.6, 0]
  reference: {type: circle, start_pose: [1, 0, 0], speed: 1.0, yaw_rate: 1.0}
  controller: {type: neural, A: 5, B: 3, D: 3, k2: 2, k3: 4, tau: 0.05}
  rover: {ideal: true}

# The bounded-turn kind (neural_bounded: eq 11's correction through a second shunting
# neuron, |w - wd| <= Bw), same gains as the neural runs above, Aw = Bw = 10.
- name: straight_bounded
  dt: 0.01
  duration: 10
  start: [0, 3.2, 0]
  reference: {type: line, start: [0, 5, 0], speed: 1.0}
  controller: {type: neural_bounded, A: 5, B: 3, D: 3, k2: 5, k3: 2, Aw: 10, Bw: 10, tau: 0.5}
  rover: {ideal: true}

- name: circle_bounded
  dt: 0.01
  duration: 10
  start: [0, -0.6, 0]
  reference: {type: circle, center: [0, 0], radius: 1, speed: 1.0, start_angle: 0, direction: ccw}
  controller: {type: neural_bounded, A: 5, B: 3, D: 3, k2: 2, k3: 4, Aw: 10, Bw: 10, tau: 0.05}
  rover: {ideal: true}

- name: circle_lag_bounded
  dt: 0.01
  duration: 10
  start: [0, -0.6, 0]
  reference: {type: circle, center: [0, 0], radius: 1, speed: 1.0, start_angle: 0, direction: ccw}
  controller: {type: neural_bounded, A: 5, B: 3, D: 3, k2: 2, k3: 4, Aw: 10, Bw: 10, tau: 0.05}
  rover: {lag_k: 5}

- name: circle_from_pose_bounded
  dt: 0.01
  duration: 10
  start: [0, -0.6, 0]
  reference: {type: circle, start_pose: [1, 0, 0], speed: 1.0, yaw_rate: 1.0}
  controller: {type: neural_bounded, A: 5, B: 3, D: 3, k2: 2, k3: 4, Aw: 10, Bw: 10, tau: 0.05}
  rover: {ideal: true}
