name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
trajectory:
  file: trajectory_file_columns.csv
# expect: trajectory.file (line 9, column 9)
# expect: trajectory_file_columns.csv line 2: 2 columns, but each row needs 1 (p = 1 output)
