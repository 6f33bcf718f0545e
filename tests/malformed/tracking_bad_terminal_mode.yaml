name: corpus
A: [[1.0, 1.0], [0.0, 1.0]]
B: [[0.5], [1.0]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 0.1]}
R: 1.0
N: 5
constraints:
  terminal: tracking
tracking:
  terminal: invarient

# expect: tracking.terminal (line 11
# expect: did you mean `invariant`
