name: corpus
A: [[0.9, 0.1], [0.0, 0.8]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
estimator:
  x0: [0.0, 0.0, 0.0]
# expect: estimator.x0 (line 9
# expect: has 3 entries, expected 2
