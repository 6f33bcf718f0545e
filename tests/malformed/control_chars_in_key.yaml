name: corpus
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
"\e]0;pwned\a\e[2J": 1
# expect: unknown key `\u{1b}]0;pwned\u{7}\u{1b}[2J`
# expect: (line 8
