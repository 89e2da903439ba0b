name: TWR EV3, LQR, no saturation, gyro drift 0.25 deg/s
description: The pitch the controller sees drifts at 0.25 deg/s (an integrated gyro; thesis
  Fig. 5.31, 5.38, A.6.10 mode 2).
plant:
  system: twr
  params: ev3
  motor: ev3-large
model: A
controller:
  kind: lqr
  Q:
  - 20
  - 1
  - 1
  - 1
  - 5
  R:
  - 10
  - 10
saturation:
  kind: none
  vmax: 8.3
initial:
  pitch: 10
simulation:
  dt: 0.0001
  duration: 10
  integrator: euler
  conventions: thesis
sensors:
- state: pitch
  drift: 0.25
