name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
# expect: C[0] (line 4
# expect: has 3 entries
# expect: 2 columns
