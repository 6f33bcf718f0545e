name: corpus
A: [[0.9, 0.1], [0.0, 0.8]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
simulation:
  measured: {points: [[0.0], [1.0]], hold: 5}
# expect: simulation.measured (line 9
# expect: without its matrix
# expect: measured_disturbance
