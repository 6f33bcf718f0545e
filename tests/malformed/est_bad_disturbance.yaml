name: corpus
A: [[0.9, 0.1], [0.0, 0.8]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
estimator:
  disturbance: ouput
# expect: estimator.disturbance (line 9
# expect: is not a disturbance model
# expect: did you mean `output`
