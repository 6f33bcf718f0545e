# Inverted pendulum on a cart, linearised about the upright position: the
# "Inverted Pendulum" model of the University of Michigan Control Tutorials
# (CTMS) with cart mass M = 0.5 kg, pendulum mass m = 0.2 kg, cart friction
# b = 0.1 N s/m, pendulum inertia I = 0.006 kg m², pivot-to-centre length
# l = 0.3 m and g = 9.8 m/s². With q = I (M + m) + M m l² = 0.0132:
#   A = [[0, 1, 0, 0],
#        [0, -(I + m l²) b / q, m² g l² / q, 0],
#        [0, 0, 0, 1],
#        [0, -m l b / q, m g l (M + m) / q, 0]],
#   B = [[0], [(I + m l²) / q], [0], [m l / q]].
# States [x (m), dx/dt, phi (rad, deviation from upright), dphi/dt], input the
# force on the cart (N). Both the cart position and the angle are outputs, with
# one input: the steady-state target problem is non-square (least squares).
name: inverted_pendulum
dt: 0.02
continuous: true
A: [[0.0, 1.0, 0.0, 0.0],
    [0.0, -0.181818181818, 2.672727272727, 0.0],
    [0.0, 0.0, 0.0, 1.0],
    [0.0, -0.454545454545, 31.181818181818, 0.0]]
B: [[0.0], [1.818181818182], [0.0], [4.545454545455]]
C: [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]
Q: {diag: [10.0, 0.0, 10.0, 0.0]}
R: 0.1
N: 40
constraints:
  u: {min: [-10.0], max: [10.0]}
  x: {min: [-1.0, -.inf, -0.3, -.inf], max: [1.0, .inf, 0.3, .inf]}
trajectory:
  # Move the cart 0.4 m to the right and back, pendulum upright throughout.
  points: [[0.0, 0.0], [0.4, 0.0], [0.0, 0.0]]
  hold: 150
simulation:
  x0: [0.0, 0.0, 0.05, 0.0]
  steps: 450
