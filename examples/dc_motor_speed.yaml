# DC motor speed control with a plant that is not the model, made offset-free by an
# output-disturbance estimator. The model is "DC Motor Speed: System Modeling" of the
# University of Michigan Control Tutorials for MATLAB and Simulink (CTMS): rotor
# inertia J = 0.01 kg m², viscous friction b = 0.1 N m s, motor constant
# K = 0.01 N m/A, armature resistance R = 1 ohm and inductance L = 0.5 H.
# States [omega (rad/s), i (A)], input the armature voltage V:
#   domega/dt = (-b omega + K i) / J     = -10 omega + 1 i
#   di/dt     = (-K omega - R i + V) / L = -0.02 omega - 2 i + 2 V
# Only the speed is measured. The plant's rotor is 30 % heavier (J = 0.013) and its
# friction 20 % higher (b = 0.12) than the model's: without the estimator the speed
# settles 14 % off the 0.3 rad/s setpoint (examples/dc_motor_speed_plain.yaml); with
# it, on the setpoint.
name: dc_motor_speed
dt: 0.05
continuous: true
A: [[-10.0, 1.0], [-0.02, -2.0]]
B: [[0.0], [2.0]]
C: [[1.0, 0.0]]
Q: {diag: [100.0, 0.0]}
R: 0.01
S: 0.05
N: 20
constraints:
  u: {min: [-12.0], max: [12.0]}
  du: {min: [-1.0], max: [1.0]}
estimator:
  disturbance: output      # a constant offset on the measured speed (nd = p = 1)
  Qn: {diag: [1.0e-4, 1.0e-4, 1.0e-3]}
  Rn: 1.0e-4
trajectory:
  points: [[0.8], [-0.5], [0.3]]
  hold: 50
simulation:
  steps: 150
  plant:
    A: [[-9.230769230769231, 0.7692307692307692], [-0.02, -2.0]]
    B: [[0.0], [2.0]]
