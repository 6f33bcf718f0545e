name: corpus
A: [[0.9, 0.1], [0.0, 0.8]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
measured_disturbance:
  B: [[0.0], [1.0]]
simulation:
  measured: {points: [[0.0], [1.0]], times: [0]}
# expect: simulation.measured.times (line 11
# expect: has 1 entry but there are 2 points
