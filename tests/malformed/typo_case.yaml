name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
# expect: unknown key `q`
# expect: did you mean `Q`
