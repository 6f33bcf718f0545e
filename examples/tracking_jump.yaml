# MPC for tracking (terminal: tracking): the double integrator with setpoint jumps that
# the classic invariant terminal set cannot follow. With terminal: invariant the jump
# from 4.5 to -4.5 makes every QP infeasible (the new target's terminal set is out of
# reach in N = 5 steps under |u| <= 0.5, |velocity| <= 1), and the setpoint 7 is
# outside |x1| <= 5 altogether. With tracking, an artificial steady state in the QP
# keeps every step feasible: the output follows 0, 4.5, -4.5 and settles on 4.95 for
# r = 7, the admissible steady state closest to it (|x1| <= 5 contracted by
# lambda = 0.99 about the centre x1 = 0).
name: tracking_jump
dt: 1.0
A: [[1.0, 1.0], [0.0, 1.0]]
B: [[0.5], [1.0]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 0.1]}
R: 1.0
N: 5
constraints:
  u: {min: [-0.5], max: [0.5]}
  x: {min: [-5.0, -1.0], max: [5.0, 1.0]}
  terminal: tracking
tracking:
  offset_weight: 100.0
  contraction: 0.99
  terminal: invariant
trajectory:
  points: [[0.0], [4.5], [-4.5], [7.0]]
  hold: 25
simulation:
  steps: 100
