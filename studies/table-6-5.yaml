name: Thesis Table 6.5 - maximum initial pitch, Maxon EC 60 flat 48 V motor
description: >
  Model A with the Maxon EC 60 flat motor (Table 6.4; the code's values of appendix
  A.5.4: Rm = 1.1 ohm, Kt = Kb = 0.113, Jm = 8.35e-5 kg m^2, body mass +0.55 kg) at its
  48 V supply, hard and soft input constraints.
base: bases/twr-ev3.yaml
set:
  controller.on_solver_failure: stop  # compared with the thesis's MATLAB
  plant.motor: maxon-ec60-48v
  saturation.vmax: null          # the motor's own 48 V
output: results/tables/table-6-5
compute:
  kind: max_angle
axes:
  - name: controller
    cases:
      - label: LQR, hard
        set: {controller.kind: lqr, saturation.kind: hard}
      - label: LQG, hard
        set: {controller.kind: lqg, saturation.kind: hard}
      - label: Freezing, hard
        set: {controller.kind: freezing, saturation.kind: hard}
      - label: Freezing with EKF, hard
        set: {controller.kind: freezing-ekf, estimator.form: thesis, saturation.kind: hard}
      - label: Freezing, soft
        set: {controller.kind: freezing, saturation.kind: soft}
      - label: Freezing with EKF, soft
        set: {controller.kind: freezing-ekf, estimator.form: thesis, saturation.kind: soft}
reference:
  source: thesis Table 6.5 (section 6.5.2)
  unit: deg
  tolerance: 0.1
  cells:
    - {at: {controller: "LQR, hard"}, value: 56.3}
    - {at: {controller: "LQG, hard"}, value: 56.3}
    - {at: {controller: "Freezing, hard"}, value: 90}
    - {at: {controller: "Freezing with EKF, hard"}, value: 90}
    - {at: {controller: "Freezing, soft"}, value: 88.0,
       note: &soft "soft constraint, on_solver_failure: stop, double precision (the thesis's
         MATLAB's): the limit is where a step of the 6-state augmented CARE (cond(P) grows
         about as x6^2, past 1e20) has no solution the acceptance rule accepts
         (control/acceptance.py accepts); results/soft-limits/soft-limits.md gives, per cell, this
         limit measured from perturbed starts and with 1 and 2 BLAS threads (a range where
         they differ), the limit with on_solver_failure: hold (the robot's: it falls) and
         what ends its first failing run. The thesis's MATLAB accepted steps past ours, so
         its soft-constraint numbers are not reproduced to 0.1 deg"}
    - {at: {controller: "Freezing with EKF, soft"}, value: 86.2,
       note: &ekfsoft "soft constraint with the thesis's EKF for it (A.6.12,
         estimator.form: thesis): the filter on x1..x4 and x6, driven by w and stepped as
         the listing steps it, lags the state while x6 grows by orders of magnitude, and
         its estimated pitch in the feedback drives x6 away (what ends the first failing run
         is in the next note). Stepped as
         the plant (estimator.step: plant) the same filter changes nothing against the run
         without it (docs/guide/thesis-numbers.md)"}
