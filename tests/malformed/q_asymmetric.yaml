name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: [[1.0, 0.5], [0.0, 1.0]]
R: 1.0
N: 10
# expect: Q (line 5
# expect: not symmetric
