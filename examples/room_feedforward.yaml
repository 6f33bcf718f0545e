# A heated room whose outdoor temperature is measured and fed forward, with the
# thermostat schedule previewed over the horizon. Two thermal masses (the room air
# T_r and the walls T_w, in °C), heater power u in kW; per hour the model is
#   dT_r/dt = -0.3 T_r + 0.1 T_w + 0.5 u + 0.2 T_out
#   dT_w/dt = 0.05 T_r - 0.08 T_w + 0.03 T_out
# and below every rate is divided by 3600 (time in seconds, sampled every 15 min).
# The outdoor temperature T_out is the measured disturbance v (B = Bv, D = 0): the
# controller shifts its steady-state targets and its prediction with v(k), so a cold
# snap is met by more heat at once instead of after the room has cooled. The
# setpoint (21 °C by day, 17 °C at night) is known in advance (preview), so the heater
# starts before the schedule changes.
name: room_feedforward
dt: 900.0
continuous: true
A: [[-8.333333333333333e-5, 2.777777777777778e-5], [1.388888888888889e-5, -2.222222222222222e-5]]
B: [[1.388888888888889e-4], [0.0]]
C: [[1.0, 0.0]]
Q: {diag: [10.0, 0.0]}
R: 0.05
N: 24
constraints:
  u: {min: [0.0], max: [20.0]}
  y: {min: [15.0], max: [26.0]}
measured_disturbance:
  B: [[5.555555555555556e-5], [8.333333333333333e-6]]
trajectory:
  points: [[21.0], [17.0], [21.0], [17.0]]
  times: [0, 56, 96, 152]
  preview: true
simulation:
  x0: [19.0, 14.0]
  steps: 192
  measured:
    points: [[5.0], [-5.0], [0.0]]
    times: [0, 40, 120]
