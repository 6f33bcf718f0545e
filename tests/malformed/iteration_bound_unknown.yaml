name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
codegen:
  iteration_bound: always
# expect: codegen.iteration_bound
# expect: line 9
# expect: write certified
# expect: or cap
