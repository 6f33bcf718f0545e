name: corpus
A: [[0.9, 0.1], [0.0, 0.8]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
simulation:
  disturbance:
    input: {at: -5, value: [0.5]}
# expect: simulation.disturbance.input.at (line 10
# expect: outside the allowed range
# expect: integer between 0
