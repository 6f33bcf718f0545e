name: corpus
A: [[1.0, 1.0], [0.0, 1.0]]
B: [[0.5], [1.0]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 0.1]}
R: 1.0
N: 5
constraints:
  x: {min: [-5.0, 0.5], max: [5.0, 1.0]}
  terminal: tracking

# expect: constraints.terminal (line 10
# expect: no steady state of the model lies strictly inside the constraints
