name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
simulation:
  x0: [1.0]
# expect: simulation.x0
# expect: has 1 entry, expected 2
