name: TWR EV3 robot, LQR, 15 ms, EV3 sensors, hard 8.3 V
description: >-
  What the robot will do with the thesis's LQR (section 6.6): the fixed gain
  run every 15 ms with a zero-order hold, gyro rate in 1 deg/s steps integrated
  to pitch, encoders in 1 deg steps, duty cycle in 1 % steps of an 8.3 V
  battery; the gain is dlqr's for the zero-order hold at 15 ms, and the ticks
  and delay are the ev3dev brick's timing profile. Without implementation: it is
  the exact 0.1 ms simulation (thesis: 20.9 deg with hard 8.3 V saturation).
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
  vmax: 8.3            # V, the full battery
initial:
  pitch: 15            # degrees
simulation:
  dt: 1.0e-4           # plant step [s]
  duration: 10
  integrator: euler
implementation:
  period: 15 ms        # controller period: what ev3dev's Python 3.5 holds (thesis: 4 ms)
  timing: ev3dev-stretch-py35   # the brick's loop cost, jitter and spikes (delay = its reads, arithmetic, writes)
  design: discrete     # gains for the zero-order hold at the period (dlqr; DARE per table cell)
  table: build         # LQR: the fixed gain (a table would be constant)
  quantisation: {gyro: 1, encoder: 1, duty: 1, speed: 1}   # deg/s, deg, % of battery, deg/s
  battery: 8.3         # V
  pitch: gyro          # pitch integrated from the gyro rate, as on the robot
  wheel_rate: speed    # the motors' tacho speed (1 deg/s) + the gyro rate
sweep:
  lo: 0
  hi: 40
  coarse_step: 2
reference:
  max_angle_deg: 16
  # the thesis's robot ran its table at 4 ms on LEGO's firmware from Simulink (thesis 3.3);
  # ev3dev's CPython 3.5 cannot go much shorter (`twrctl lut` names the shortest period
  # the profile twrctl/data/timing/ev3dev-stretch-py35.json holds),
  # so this scenario runs at 15 ms (Pybricks' Gyro Boy period); results/period/ compares periods
  source: thesis Table 6.6, LEGO EV3 implementation at 4 ms (simulation with hard 8.3 V, 0.1 ms exact gains - 20.9 deg)
