name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: 2.0
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
D: [[0.0]]
# expect: C
# expect: bare number means c·I
# expect: 1×2
