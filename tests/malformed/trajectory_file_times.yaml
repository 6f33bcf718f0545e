name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
trajectory:
  file: trajectory_file_times.csv
  times: [0]
# expect: trajectory.times (line 10, column 10)
# expect: times cannot be given for the rows of a file
