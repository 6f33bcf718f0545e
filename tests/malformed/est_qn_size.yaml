name: corpus
A: [[0.9, 0.1], [0.0, 0.8]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
estimator:
  Qn: [[1.0, 0.0], [0.0, 1.0]]
# expect: estimator.Qn (line 9
# expect: has 2 rows
# expect: n + nd = 2 + 1 = 3
