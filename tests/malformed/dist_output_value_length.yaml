name: corpus
A: [[0.9, 0.1], [0.0, 0.8]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
simulation:
  disturbance:
    output: {at: 10, value: [0.1, 0.1, 0.1]}
# expect: simulation.disturbance.output.value (line 10
# expect: has 3 entries, expected 1
