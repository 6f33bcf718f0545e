name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.005], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
estimator:
  disturbance: output
# expect: estimator.disturbance (line 9
# expect: not detectable
# expect: rank [[A - I, Bd], [C, Cd]] = n + nd = 3
# expect: nd <= p
# expect: disturbance: input
