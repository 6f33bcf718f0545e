name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
trajectory:
  file: no_such_reference.csv
# expect: trajectory.file (line 9, column 9)
# expect: cannot read no_such_reference.csv
# expect: relative to the spec's folder
