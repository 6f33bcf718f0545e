# Quadcopter (Crazyflie-like, 12 states, 4 rotor thrusts), the linearised hover model
# of the OSQP documentation's MPC example (also used in the OSQP and TinyMPC papers),
# already discrete-time (Ts = 0.1 s). States [roll, pitch, yaw, x, y, z, their rates];
# inputs the deviations of the four thrusts from the hover thrust u0 = 10.5916.
# Constraints as in that example: thrusts in [9.6, 13] (so u in [9.6 - u0, 13 - u0]),
# |roll|, |pitch| <= pi/6 and z >= -1. Weights Q = diag(0, 0, 10, 10, 10, 10, 0, 0, 0,
# 5, 5, 5), R = 0.1 I, N = 10. Outputs x, y, z and yaw; closed loop: climb by 1 m with
# a 1 rad yaw turn, then a 2 m sideways move (thrust and attitude limits active).
# The names and units label check's report, the figures and the emitted comments.
name: quadcopter
dt: 0.1
names:
  x: [roll, pitch, yaw, x position, y position, height, roll rate, pitch rate, yaw rate,
      x speed, y speed, climb rate]
  u: [thrust 1, thrust 2, thrust 3, thrust 4]
  y: [x position, y position, height, yaw]
units:
  x: [rad, rad, rad, m, m, m, rad/s, rad/s, rad/s, m/s, m/s, m/s]
  y: [m, m, m, rad]
A: [[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0],
    [0.0488, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0016, 0.0, 0.0, 0.0992, 0.0, 0.0],
    [0.0, -0.0488, 0.0, 0.0, 1.0, 0.0, 0.0, -0.0016, 0.0, 0.0, 0.0992, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0992],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
    [0.9734, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0488, 0.0, 0.0, 0.9846, 0.0, 0.0],
    [0.0, -0.9734, 0.0, 0.0, 0.0, 0.0, 0.0, -0.0488, 0.0, 0.0, 0.9846, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.9846]]
B: [[0.0, -0.0726, 0.0, 0.0726],
    [-0.0726, 0.0, 0.0726, 0.0],
    [-0.0152, 0.0152, -0.0152, 0.0152],
    [0.0, -0.0006, 0.0, 0.0006],
    [0.0006, 0.0, -0.0006, 0.0],
    [0.0106, 0.0106, 0.0106, 0.0106],
    [0.0, -1.4512, 0.0, 1.4512],
    [-1.4512, 0.0, 1.4512, 0.0],
    [-0.3049, 0.3049, -0.3049, 0.3049],
    [0.0, -0.0236, 0.0, 0.0236],
    [0.0236, 0.0, -0.0236, 0.0],
    [0.2107, 0.2107, 0.2107, 0.2107]]
C: [[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]
Q: {diag: [0.0, 0.0, 10.0, 10.0, 10.0, 10.0, 0.0, 0.0, 0.0, 5.0, 5.0, 5.0]}
R: 0.1
N: 10
constraints:
  u: {min: [-0.9916, -0.9916, -0.9916, -0.9916], max: [2.4084, 2.4084, 2.4084, 2.4084]}
  x: {min: [-0.5235987755982988, -0.5235987755982988, -.inf, -.inf, -.inf, -1.0, -.inf, -.inf, -.inf, -.inf, -.inf, -.inf],
      max: [0.5235987755982988, 0.5235987755982988, .inf, .inf, .inf, .inf, .inf, .inf, .inf, .inf, .inf, .inf]}
trajectory:
  points: [[0.0, 0.0, 1.0, 1.0], [0.0, 2.0, 1.0, 1.0]]
  times: [0, 60]
simulation:
  steps: 120
certify:                 # the box of `mpc-gen certify` where the constraints leave states unbounded
  x: {min: [-.inf, -.inf, -0.5, -0.5, -0.5, -.inf, -1.0, -4.0, -0.5, -0.5, -0.5, -0.5],
      max: [.inf, .inf, 1.5, 0.5, 2.5, 1.5, 1.0, 3.0, 4.0, 0.5, 2.0, 1.5]}
