# The controller of examples/cortex_m_app: a DC motor position servo for a Cortex-M4F,
# in single precision and with the small-flash layout (README, "On a microcontroller").
# The motor is examples/dc_motor.yaml's (the CTMS "DC Motor Position" model): states
# angle (rad), speed (rad/s) and armature current (A), input the voltage (V), output the
# angle. The voltage is limited to +-6 V and the current to +-3 A; the angle steps to
# 0.5 rad and then to -0.2 rad, and both limits become active on each step.
name: servo
dt: 0.05
continuous: true
A: [[0.0, 1.0, 0.0], [0.0, -10.0, 1.0], [0.0, -0.02, -2.0]]
B: [[0.0], [0.0], [2.0]]
C: [[1.0, 0.0, 0.0]]
Q: {diag: [100.0, 0.01, 0.01]}
R: 0.1
N: 20
names: {x: [angle, speed, current], u: [voltage], y: [angle]}
units: {x: [rad, rad/s, A], u: [V], y: [rad]}
constraints:
  u: {min: [-6.0], max: [6.0]}
  x: {min: [-.inf, -.inf, -3.0], max: [.inf, .inf, 3.0]}
trajectory:
  points: [[0.0], [0.5], [-0.2]]
  times: [0, 10, 100]
simulation:
  steps: 200           # app.c and src/main.rs run as many (APP_STEPS, STEPS)
codegen:
  scalar: f32          # the Cortex-M4F's FPU is single precision
  footprint: small     # the small-flash layout: about half the flash of `fast`
