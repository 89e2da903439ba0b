name: TWR EV3 robot, freezing Model A, 15 ms lookup table, EV3 sensors, hard 8.3 V
description: >-
  What the robot will do with the thesis's freezing controller (section 6.6,
  appendix A.6.14): gains K1..K4 from a lookup table over pitch -20..20 deg
  (1 deg) x pitch rate -130..130 deg/s (5 deg/s), nearest neighbour, K5
  fixed, run every 15 ms with EV3 sensor and duty quantisation. The gains are
  designed for the sampled plant (the DARE of each cell's zero-order hold at
  15 ms) and the ticks and delay are the ev3dev brick's timing profile.
plant:
  system: twr
  params: ev3
  motor: ev3-large
model: A
controller:
  kind: freezing
  Q: [20, 1, 1, 1, 5]
  R: [10, 10]
saturation:
  kind: hard
  vmax: 8.3
initial:
  pitch: 15
simulation:
  dt: 1.0e-4
  duration: 10
  integrator: euler
implementation:
  period: 15 ms        # what ev3dev's Python 3.5 holds with margin (thesis: 4 ms)
  timing: ev3dev-stretch-py35   # the brick's loop cost, jitter and spikes (delay = its reads, arithmetic, writes)
  design: discrete     # gains for the zero-order hold at the period (dlqr; DARE per table cell)
  table: build         # or the path of a file written by `twrctl lut`
  grid:
    x3: {lo: -20, hi: 20, step: 1}       # pitch [deg]
    x4: {lo: -130, hi: 130, step: 5}     # pitch rate [deg/s]
  lookup: nearest      # nearest | bilinear
  quantisation: {gyro: 1, encoder: 1, duty: 1, speed: 1}
  battery: 8.3
  pitch: gyro          # pitch integrated from the gyro rate, as on the robot
  wheel_rate: speed    # the motors' tacho speed (1 deg/s) + the gyro rate
sweep:
  lo: 0
  hi: 40
  coarse_step: 2
reference:
  max_angle_deg: 18
  # the thesis's robot ran its table at 4 ms on LEGO's firmware from Simulink (thesis 3.3);
  # ev3dev's CPython 3.5 cannot go much shorter (`twrctl lut` names the shortest period
  # the profile twrctl/data/timing/ev3dev-stretch-py35.json holds),
  # so this scenario runs at 15 ms (Pybricks' Gyro Boy period); results/period/ compares periods
  source: thesis Table 6.6, LEGO EV3 implementation at 4 ms (simulation with hard 8.3 V - 20.9 deg, soft - 16.8 deg)
