name: corpus
A: [[0.9, 0.1], [0.0, 0.8]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
estimator:
  disturbance:
    Bd: [[1.0], [0.0]]
    Cd: [[0.0], [1.0]]
# expect: estimator.disturbance.Cd (line 11
# expect: has 2 rows
# expect: p = 1 rows
