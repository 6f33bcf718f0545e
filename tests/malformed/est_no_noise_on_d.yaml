name: corpus
A: [[0.9, 0.1], [0.0, 0.8]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
estimator:
  disturbance: input
  Qn: {diag: [1.0e-3, 1.0e-3, 0.0]}
# expect: estimator.Qn (line 10
# expect: no stabilising solution
# expect: no noise on the disturbance state(s) d0
# expect: Qn[2][2] = 0
# expect: positive Qn entry
# expect: diag: [0.001, 0.001, 0.001]
