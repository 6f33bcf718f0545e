name: corpus
A: [[0.9, 0.1], [0.0, 0.8]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
D: [[0.5]]
N: 10
estimator: {}
# expect: D (line 7
# expect: an estimator needs D = 0
# expect: D[0][0] = 0.5
