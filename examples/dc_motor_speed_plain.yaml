# The DC motor speed loop of examples/dc_motor_speed.yaml without the estimator: the
# controller is given the plant state and trusts its model, so with the heavier rotor
# and the higher friction of the plant the speed settles with an offset that no weight
# removes (0.04 rad/s, 14 %, on the 0.3 rad/s setpoint). Kept as the baseline of the
# README figure "Output feedback".
name: dc_motor_speed_plain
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
trajectory:
  points: [[0.8], [-0.5], [0.3]]
  hold: 50
simulation:
  steps: 150
  plant:
    A: [[-9.230769230769231, 0.7692307692307692], [-0.02, -2.0]]
    B: [[0.0], [2.0]]
