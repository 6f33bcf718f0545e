# Oscillating masses: the chain of Wang & Boyd, "Fast model predictive control using
# online optimization" (IEEE TCST 2010), a benchmark of the OSQP and TinyMPC papers:
# six unit masses in a row, joined to each other and to walls on both sides by springs
# of stiffness 1, no damping. States [positions p1..p6, velocities v1..v6]; three
# actuators exert tensions between masses 1-2, 3-4 and 5-6 (our reading of the
# paper's figure). Continuous model discretised with Ts = 0.5 s (ZOH). Constraints as
# in the paper: |u| <= 0.5 and the state box |x| <= 4, Q = I, R = I, N = 30: 90
# variables and 450 two-sided rows (90 input bounds, 360 state bounds), 900 one-sided
# rows as `check` counts them. Output: position 1; regulation to rest from a large
# initial displacement, which saturates the actuators for the first steps.
name: oscillating_masses
dt: 0.5
continuous: true
A: [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
    [-2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [1.0, -2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, -2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, -2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 1.0, -2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 1.0, -2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]
B: [[0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [-1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, 0.0, -1.0]]
C: [[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]
Q: 1.0
R: 1.0
N: 30
constraints:
  u: {min: [-0.5, -0.5, -0.5], max: [0.5, 0.5, 0.5]}
  x: {min: [-4.0, -4.0, -4.0, -4.0, -4.0, -4.0, -4.0, -4.0, -4.0, -4.0, -4.0, -4.0], max: [4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0]}
simulation:
  x0: [1.5, -1.0, 1.5, -1.5, 1.0, -1.5, 0.0, 0.5, 0.0, -0.5, 0.0, 0.5]
  steps: 100
codegen:
  # Cold starts on sampled states (anywhere in the state box) take up to ~110
  # iterations.
  max_iter: 400
