name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0, 1.0, 0.0], [0.1, 0.0, 1.0]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 900
# expect: N
# expect: variables
# expect: limit
