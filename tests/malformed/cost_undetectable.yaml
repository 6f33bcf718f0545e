name: corpus
A: [[1.5, 0.0], [0.0, 0.5]]
B: [[1.0], [1.0]]
C: [[1.0, 0.0]]
Q: {diag: [0.0, 1.0]}
R: 1.0
N: 10
# expect: Q (line
# expect: not detectable
# expect: 1.5
