name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
constraints:
  u: {min: 1e300, max: -1e300}
# expect: constraints.u.min[0] (line 9
# expect: the bound 1e300
