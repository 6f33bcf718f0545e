name: corpus
A: [[0.9, 0.1], [0.0, 0.8]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
simulation:
  disturbance:
    input: {at: 10, value: [0.5, 0.5]}
# expect: simulation.disturbance.input.value (line 10
# expect: has 2 entries, expected 1
