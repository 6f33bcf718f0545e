# The double integrator, the textbook first test of any MPC scheme (e.g. Borrelli,
# Bemporad & Morari, "Predictive Control for Linear and Hybrid Systems", 2017):
# position p and velocity v of a unit mass pushed by a bounded force, sampled
# exactly (zero-order hold) at dt = 0.1 s:  p+ = p + dt v + dt²/2 u,  v+ = v + dt u.
# Regulation to the origin from rest at p = 3 with |u| <= 1, |v| <= 2, and the
# maximal admissible invariant set of the LQR law as terminal set (dual mode).
name: double_integrator
dt: 0.1
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.005], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 0.1]}
R: 0.1
N: 30
constraints:
  u: {min: [-1.0], max: [1.0]}
  x: {min: [-10.0, -2.0], max: [10.0, 2.0]}
  terminal: invariant
simulation:
  x0: [3.0, 0.0]
  steps: 120
