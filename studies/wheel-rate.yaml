name: Which wheel-rate estimator the robot runs - maximum initial pitch against the estimator
description: >
  The EV3 robot's controllers as the brick runs them (scenarios/robot/: the fixed gain
  for LQR, a 41 x 53 table for freezing Model A, both designed for the zero-order hold at
  the period; EV3 sensor and duty quantisation, hard 8.3 V), at the default 15 ms period on
  the default brick timing profile, with each wheel-rate estimator the robot program
  offers: ev3dev's tacho `speed` as its driver computes it (twrctl/sim/tacho.py: the
  counts over the last 4 to 64 encoder edges that span 20 ms, copied to sysfs at 500 Hz),
  the encoder position (2 ms old) differenced over 1 to 5 loops, and the true rate for
  reference (no robot can read it). Judged two ways over the last second of 10 s: settled
  (within 0.5 deg and 5 deg/s, the thesis's criterion) and upright (within 3 deg and
  150 deg/s: it has not fallen, a limit cycle allowed). The robot program's default
  (`wheel_rate`, `wheel_rate_window`) is the estimator with the largest upright angle for
  both controllers.
base: ../scenarios/robot/twr-ev3-lqr.yaml
set:
  initial.pitch: 10
  implementation.timing: ev3dev-stretch-py35
  implementation.period: 0.015
output: results/wheel-rate/wheel-rate
compute:
  kind: max_angle
  lo: 0
  hi: 30
  tol: 0.1
  coarse_step: 3
axes:
  - name: controller
    cases:
      - label: LQR
        set: {controller.kind: lqr}
      - label: freezing A table
        set: {controller.kind: freezing, model: A}
  - name: estimator
    cases:
      - label: driver speed
        set: {implementation.wheel_rate: speed}
      - label: difference 1
        set: {implementation.wheel_rate: difference, implementation.wheel_rate_window: 1}
      - label: difference 2
        set: {implementation.wheel_rate: difference, implementation.wheel_rate_window: 2}
      - label: difference 3
        set: {implementation.wheel_rate: difference, implementation.wheel_rate_window: 3}
      - label: difference 5
        set: {implementation.wheel_rate: difference, implementation.wheel_rate_window: 5}
      - label: difference 8
        set: {implementation.wheel_rate: difference, implementation.wheel_rate_window: 8}
      - label: true rate
        set: {implementation.wheel_rate: exact}
  - name: judged
    cases:
      - label: settled
        set: {criterion.pitch_tol: 0.5, criterion.rate_tol: 5}
      - label: upright
        set: {criterion.pitch_tol: 3, criterion.rate_tol: 150}
table:
  columns: estimator
  digits: 1
