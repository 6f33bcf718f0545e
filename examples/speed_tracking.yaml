# Speed-profile tracking: the paper's case of a vehicle following a speed profile
# given as a vector of setpoints, with dual-mode MPC and constraint handling.
#
# Model (continuous time, discretised here by zero-order hold with dt):
#   m dv/dt = F - c v         v: speed [m/s], F: traction force [kN]
#   tau dF/dt = u - F         u: commanded force [kN], first-order actuator lag
# with mass m = 1000 kg, drag coefficient c = 50 N s/m and actuator time constant
# tau = 0.5 s, i.e. dv/dt = F - 0.05 v and dF/dt = 2 u - 2 F (F in kN, v in m/s).
# The output is the speed. Bounds: 2 kN of traction, 3 kN of braking, the force
# may change by at most 0.3 kN per 0.1 s step, and the speed stays in [0, 20] m/s.
name: speed_tracking
dt: 0.1
continuous: true
A: [[-0.05, 1.0], [0.0, -2.0]]
B: [[0.0], [2.0]]
C: [[1.0, 0.0]]
Q: {diag: [10.0, 0.1]}
R: 1.0
S: {diag: [2.0]}
P: dare
N: 20
constraints:
  u:  {min: [-3.0], max: [2.0]}
  du: {min: [-0.3], max: [0.3]}
  y:  {min: [0.0], max: [20.0]}
trajectory:
  # The speed profile [m/s]: each setpoint held for 8 s (80 steps).
  points: [[0.0], [5.0], [12.0], [8.0], [15.0], [10.0], [0.0]]
  hold: 80
  interpolate: step
  preview: true
simulation:
  x0: [0.0, 0.0]
  u_prev: [0.0]
  steps: 600
