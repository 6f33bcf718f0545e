name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1], [0.2]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
# expect: B (line 3
# expect: has 3 rows
# expect: A is 2×2
