name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
constraints:
  y: {max: [1.0]}
  soft: {y: 1e-300}
# expect: constraints.soft.y (line 10
# expect: 1e-300 is outside the range
