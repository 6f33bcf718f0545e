# AFTI-16 aircraft, the open-loop unstable longitudinal model of Kapasouris, Athans
# and Stein (1988) used in Bemporad's MPC toolbox demo `afti16` and in the benchmark
# sets of the DAQP paper (Arnström, Bemporad & Axehill 2022) and of the OSQP paper.
# States [forward speed, angle of attack, pitch rate, pitch angle], inputs the
# elevator and flaperon deflections (degrees); outputs the angle of attack and the
# pitch angle. The continuous model is discretised here with Ts = 0.05 s (ZOH).
# Constraints: both surfaces within +-25 degrees. The demo's soft +-0.5 degree
# limit on the angle of attack is left out so that the QP has the benchmark's size
# (20 variables, 40 rows: the input bounds over N = 10). Closed loop: the pitch
# angle steps to 10 degrees and back to 0, which saturates the surfaces.
name: afti16
dt: 0.05
continuous: true
A: [[-0.0151, -60.5651, 0.0, -32.174],
    [-0.0001, -1.3411, 0.9929, 0.0],
    [0.00018, 43.2541, -0.86939, 0.0],
    [0.0, 0.0, 1.0, 0.0]]
B: [[-2.516, -13.136],
    [-0.1689, -0.2514],
    [-17.251, -1.5766],
    [0.0, 0.0]]
C: [[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
Q: {diag: [0.0, 10.0, 0.0, 10.0]}
R: 0.01
S: 0.1
N: 10
constraints:
  u: {min: [-25.0, -25.0], max: [25.0, 25.0]}
trajectory:
  points: [[0.0, 0.0], [0.0, 10.0], [0.0, 0.0]]
  times: [0, 10, 90]
simulation:
  steps: 160
certify:                 # the box of `mpc-gen certify` (states have no bounds here)
  x: {min: [-2000.0, -4.0, -35.0, -1.0], max: [100.0, 4.0, 35.0, 11.0]}
