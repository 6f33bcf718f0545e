name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
constraints:
  x: {min: [0.0, -1.0], max: [1.0, 1.0]}
  terminal: invariant
# expect: constraints.terminal (line 10
# expect: invariant terminal set is empty
