# MPC for tracking (terminal: tracking) with a setpoint the constraints do not admit:
# the DC motor speed loop of examples/dc_motor_speed_plain.yaml (CTMS "DC Motor Speed")
# with its armature current limited to |i| <= 10 A besides |V| <= 12 V. A steady speed
# w needs i = 10 w (the friction b w balances K i), so no steady speed above 1 rad/s
# is admissible (the voltage alone would allow 1.2 rad/s). The setpoint 1.5 rad/s is
# out of reach: with terminal: invariant every QP of its hold is infeasible (its
# target's terminal set is empty) and the motor stays at 0.6 rad/s on the fallback
# input; with tracking every step is solved and the speed settles on 0.99 rad/s, the
# admissible steady speed closest to 1.5 (|i| <= 10 contracted by lambda = 0.99
# about the centre w = 0), then follows the setpoint -0.6 again. The offset weight
# T = 1000, ten times Q's weight on the speed, lets the artificial steady state follow
# a reachable setpoint about as fast as the classic controller (with the default
# T = 100 the speed needs about 2 s instead of 0.5 s to settle on 0.6).
name: tracking_unreachable
dt: 0.05
continuous: true
A: [[-10.0, 1.0], [-0.02, -2.0]]
B: [[0.0], [2.0]]
C: [[1.0, 0.0]]
Q: {diag: [100.0, 0.0]}
R: 0.01
N: 20
constraints:
  u: {min: [-12.0], max: [12.0]}
  x: {min: [-.inf, -10.0], max: [.inf, 10.0]}
  terminal: tracking
tracking:
  offset_weight: 1000.0
trajectory:
  points: [[0.6], [1.5], [-0.6]]
  hold: 40
simulation:
  steps: 120
