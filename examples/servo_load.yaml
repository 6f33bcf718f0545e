# A DC motor position servo (the CTMS "DC Motor Position" model, as in dc_motor.yaml)
# that must hold its angle against an unknown load torque. Only the angle is measured.
# The plant integrates, so an output-disturbance model would not be detectable (an
# integrator cannot tell a constant output offset from a moved state); the estimator
# models the load as a constant disturbance on the input instead (disturbance: input,
# Bd = B, Cd = 0), which the integrator makes observable. At step 120 a load equal to
# 1.5 V of armature voltage starts to act: the estimate d^ picks it up and the angle
# returns to its setpoint with no offset.
name: servo_load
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
estimator:
  disturbance: input
  Qn: {diag: [1.0e-6, 1.0e-4, 1.0e-4, 1.0e-2]}
  Rn: 1.0e-6
trajectory:
  points: [[0.0], [0.5], [-0.2]]
  times: [0, 20, 220]
simulation:
  steps: 320
  disturbance:
    input: {at: 120, value: [-1.5]}
