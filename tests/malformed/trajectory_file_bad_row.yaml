name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
dt: 0.1
trajectory:
  file: trajectory_file_bad_row.csv
  interpolate: linear
# expect: trajectory.file (line 10, column 9)
# expect: trajectory_file_bad_row.csv line 4, column 2 (`y`): `1..5` is not a number
