# Unconstrained tracking of a mass-spring-damper (the classic second-order system of
# any control textbook, e.g. Ogata, "Modern Control Engineering"): mass m = 1 kg,
# spring k = 4 N/m, damper c = 0.4 N s/m, force input, position output:
#   d/dt [p, v] = [[0, 1], [-k/m, -c/m]] [p, v] + [[0], [1/m]] F.
# No constraints: the MPC law is the affine gain law of the unconstrained QP, and the
# generated controller is that gain alone (no QP routine). Without preview the
# controller sees only r(k), and a move weight S smooths the force.
name: mass_spring
dt: 0.05
continuous: true
A: [[0.0, 1.0], [-4.0, -0.4]]
B: [[0.0], [1.0]]
C: [[1.0, 0.0]]
Q: {diag: [50.0, 1.0]}
R: 0.1
S: 0.5
N: 15
trajectory:
  points: [[0.0], [1.0], [-0.5], [0.0]]
  hold: 60
  preview: false
simulation:
  x0: [0.2, 0.0]
  steps: 240
