name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
constraints:
  x: {min: [-1.0, -1.0, -1.0]}
# expect: constraints.x.min
# expect: has 3 entries, expected 2
