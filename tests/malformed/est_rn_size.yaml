name: corpus
A: [[0.9, 0.1], [0.0, 0.8]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
estimator:
  Rn: [[1.0, 0.0], [0.0, 1.0]]
# expect: estimator.Rn (line 9
# expect: has 2 rows, but it must be 1×1 (Rn is p×p: p = 1 outputs
