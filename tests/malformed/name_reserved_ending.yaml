name: ctl_status
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
# expect: name (line 1
# expect: ends in `_status`
# expect: `ctl`
