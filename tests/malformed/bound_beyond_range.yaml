name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
constraints:
  u: {max: [1e101]}
# expect: constraints.u.max[0] (line 9
# expect: 1e101
# expect: .inf
