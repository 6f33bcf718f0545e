name: corpus
A: [[1.0, 1.0], [0.0, 1.0]]
B: [[0.5], [1.0]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 0.1]}
R: 1.0
N: 5
constraints:
  terminal: invariant
  x: {min: [-5.0, -1.0], max: [5.0, 1.0]}
tracking:
  offset_weight: 10.0

# expect: tracking (line 12
# expect: the terminal constraint is not `tracking`
