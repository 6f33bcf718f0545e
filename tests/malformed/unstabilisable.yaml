name: corpus
A: [[1.2, 0.0], [0.0, 0.5]]
B: [[0.0], [0.1]]
C: [[1.0, 1.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
# expect: not stabilisable
# expect: 1.2
