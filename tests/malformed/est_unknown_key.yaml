name: corpus
A: [[0.9, 0.1], [0.0, 0.8]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
estimator:
  Qm: 1.0
# expect: estimator.Qm (line 9
# expect: unknown key
# expect: did you mean `Qn`
