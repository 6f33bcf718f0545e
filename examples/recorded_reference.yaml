# A recorded trajectory from a file: the vehicle of examples/speed_tracking.yaml
# follows a speed profile given as time stamps and speeds in recorded_reference.csv
# (REFERENCE §1, "Trajectories from a file"), ramping linearly between the rows.
# The file's first column is named t, so it is the time in seconds; the controller
# sees the profile N = 20 steps ahead and starts each ramp early.
#
# Model (continuous time, discretised by zero-order hold with dt):
#   dv/dt = F - 0.05 v     v: speed [m/s], F: traction force [kN] (1000 kg)
#   dF/dt = 2 u - 2 F      u: commanded force [kN], first-order actuator lag
name: recorded_reference
dt: 0.1
names: {x: [speed, force], u: [force command], y: [speed]}
units: {x: [m/s, kN], u: [kN], y: [m/s]}
continuous: true
A: [[-0.05, 1.0], [0.0, -2.0]]
B: [[0.0], [2.0]]
C: [[1.0, 0.0]]
Q: {diag: [10.0, 0.1]}
R: 1.0
S: {diag: [2.0]}
N: 20
constraints:
  u:  {min: [-3.0], max: [2.0]}
  du: {min: [-0.3], max: [0.3]}
  y:  {min: [0.0], max: [20.0]}
trajectory:
  file: recorded_reference.csv   # relative to this spec's folder
  interpolate: linear
simulation:
  steps: 620
