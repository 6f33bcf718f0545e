name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
trajectory:
  points: [[0.0], [1.0]]
  times: [0]
# expect: trajectory.times
# expect: 1 entry but there are 2 points
