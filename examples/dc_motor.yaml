# DC motor position servo, the "DC Motor Position" model of the University of
# Michigan Control Tutorials for MATLAB and Simulink (CTMS): rotor inertia
# J = 0.01 kg m², viscous friction b = 0.1 N m s, motor constant K = 0.01 N m/A,
# armature resistance R = 1 ohm and inductance L = 0.5 H.
# States [theta (rad), omega (rad/s), i (A)], input the armature voltage V:
#   dtheta/dt = omega
#   domega/dt = (-b omega + K i) / J    = -10 omega + 1 i
#   di/dt     = (-K omega - R i + V) / L = -0.02 omega - 2 i + 2 V
# Output: the shaft angle. The voltage is limited to +-12 V and the current to
# +-10 A. The reference ramps linearly between angles (interpolate: linear).
name: dc_motor
dt: 0.05
continuous: true
A: [[0.0, 1.0, 0.0], [0.0, -10.0, 1.0], [0.0, -0.02, -2.0]]
B: [[0.0], [0.0], [2.0]]
C: [[1.0, 0.0, 0.0]]
Q: {diag: [100.0, 0.01, 0.01]}
R: 0.01
N: 25
constraints:
  u: {min: [-12.0], max: [12.0]}
  x: {min: [-.inf, -.inf, -10.0], max: [.inf, .inf, 10.0]}
trajectory:
  points: [[0.0], [0.5], [0.5], [-0.2]]
  times: [0, 40, 160, 240]
  interpolate: linear
simulation:
  steps: 400
