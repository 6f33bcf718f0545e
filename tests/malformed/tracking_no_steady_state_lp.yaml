name: corpus
A: [[1.0, 1.0], [0.0, 1.0]]
B: [[0.5], [1.0]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 0.1]}
R: 1.0
N: 5
constraints:
  x: {min: [-5.0, -1.0], max: [0.5, 1.0]}
  y: {min: [1.0], max: [2.0]}
  terminal: tracking

# expect: constraints.terminal (line 11
# expect: no steady state of the model lies strictly inside the constraints
