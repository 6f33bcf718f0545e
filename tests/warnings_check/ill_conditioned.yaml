# The double integrator with a tiny input weight and a long horizon, in f32:
# `mpc-gen check` warns that cond(H) is far above 1e4, so that the f32 routine loses
# most of its digits and reports status 1 (ill-conditioned) on every step.
name: ill_conditioned
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.005], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 0.1]}
R: 0.0001
N: 40
constraints:
  u: {min: [-1.0], max: [1.0]}
codegen: {scalar: f32}
simulation:
  x0: [3.0, 0.0]
  steps: 20
