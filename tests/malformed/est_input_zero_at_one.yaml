name: corpus
A: [[0.5, 0.0], [0.0, 0.8]]
B: [[1.0], [1.0]]
C: [[1.0, -0.4]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
estimator:
  disturbance: input
# expect: estimator.disturbance (line 9
# expect: not detectable
# expect: but the rank is 2
# expect: disturbance: output
