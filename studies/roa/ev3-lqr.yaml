name: EV3 LQR
description: >
  Region-of-attraction example: the thesis's EV3 robot (Table 4.1) with hard saturation
  at 8.3 V, Q = diag(20,1,1,1,5), R = 10 I2, 10 s runs; initial wheel angle = pitch.
plant:
  system: twr
  params: ev3
  motor: ev3-large
model: A
controller:
  kind: lqr
  Q: [20, 1, 1, 1, 5]
  R: [10, 10]
saturation:
  kind: hard
  vmax: 8.3
initial:
  pitch: 10
simulation:
  dt: 1.0e-4
  duration: 10
