name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
trajectory:
  points: [[1.0, 2.0]]
# expect: trajectory.points[0] (line 9
# expect: has 2 entries, expected 1
