name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
constraints:
  y: {max: [1.0]}
  soft: {y: -5.0}
# expect: constraints.soft.y (line 10
# expect: must be positive
