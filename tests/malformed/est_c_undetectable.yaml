name: corpus
A: [[1.2, 0.0], [0.0, 0.5]]
B: [[1.0], [1.0]]
C: [[0.0, 1.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
estimator:
  disturbance: none
# expect: C (line 4
# expect: an estimator needs (C, A) detectable
# expect: 1.2
