# Position servomechanism: a DC motor driving a load through a flexible shaft and a
# gearbox, the model of Bemporad's MPC toolbox demo `mpcmotor` (also a benchmark of
# the DAQP paper). Shaft length 1 m, diameter 0.02 m, density 7850 kg/m³, shear
# modulus 81.5 GPa (torsional stiffness Kth = 1280.2 N m/rad); motor inertia 0.5 kg m²,
# viscous friction 0.1, armature resistance 20 ohm, motor constant 10, gear ratio 20,
# load inertia 25 kg m² (+ shaft), load friction 25. States [load angle, load speed,
# motor angle, motor speed], input the armature voltage (V). Outputs: the load angle
# and the torsional torque T = Kth (theta_L - theta_M / 20) in the shaft.
# Constraints: |V| <= 220 V, |T| <= 78.5 N m. Ts = 0.1 s (ZOH), N = 10. Closed loop:
# the load angle steps to pi rad and to -pi/2; both the voltage and the shaft torque
# limits become active.
name: dc_servo
dt: 0.1
continuous: true
A: [[0.0, 1.0, 0.0, 0.0],
    [-51.207707681713146, -0.999995067723861, 2.560385384085657, 0.0],
    [0.0, 0.0, 0.0, 1.0],
    [128.01990063378406, 0.0, -6.4009950316892015, -10.2]]
B: [[0.0], [0.0], [0.0], [1.0]]
C: [[1.0, 0.0, 0.0, 0.0], [1280.1990063378407, 0.0, -64.00995031689203, 0.0]]
Q: {diag: [10.0, 0.0, 0.0, 0.0]}
R: 0.0001
S: 0.001
N: 10
constraints:
  u: {min: [-220.0], max: [220.0]}
  y: {min: [-.inf, -78.5], max: [.inf, 78.5]}
trajectory:
  points: [[0.0, 0.0], [3.141592653589793, 0.0], [-1.5707963267948966, 0.0]]
  times: [0, 5, 70]
simulation:
  steps: 140
certify:                 # the box of `mpc-gen certify` (states have no bounds here)
  x: {min: [-2.0, -1.5, -40.0, -25.0], max: [3.5, 1.5, 70.0, 25.0]}
