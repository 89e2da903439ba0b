name: Thesis Table 6.1 - maximum initial pitch with input constraints 8.3 V and 12 V
description: >
  The EV3 robot (Table 4.1) with its own motor, supplied at 8.3 V (the brick's battery)
  or at 12 V (the motor's rated voltage), hard (eq. 5.10) and soft (eq. 6.7-6.18) input
  constraints, Models A, B and AB.
base: bases/twr-ev3.yaml
set:
  controller.on_solver_failure: stop  # compared with the thesis's MATLAB
output: results/tables/table-6-1
compute:
  kind: max_angle
axes:
  - name: controller
    cases:
      - label: LQR, hard, Model A
        set: {controller.kind: lqr, saturation.kind: hard, model: A}
      - label: LQG, hard, Model A
        set: {controller.kind: lqg, saturation.kind: hard, model: A}
      - label: Freezing, hard, Model A
        set: {controller.kind: freezing, saturation.kind: hard, model: A}
      - label: Freezing with EKF, hard, Model A
        set: {controller.kind: freezing-ekf, estimator.form: thesis, saturation.kind: hard, model: A}
      - label: Freezing, soft, Model A
        set: {controller.kind: freezing, saturation.kind: soft, model: A}
      - label: Freezing with EKF, soft, Model A
        set: {controller.kind: freezing-ekf, estimator.form: thesis, saturation.kind: soft, model: A}
      - label: Freezing with EKF, hard, Model B
        set: {controller.kind: freezing-ekf, estimator.form: thesis, saturation.kind: hard, model: B}
      - label: Freezing with EKF, hard, Model AB
        set: {controller.kind: freezing-ekf, estimator.form: thesis, saturation.kind: hard, model: AB}
      - label: Freezing with EKF, soft, Model B
        set: {controller.kind: freezing-ekf, estimator.form: thesis, saturation.kind: soft, model: B}
      - label: Freezing with EKF, soft, Model AB
        set: {controller.kind: freezing-ekf, estimator.form: thesis, saturation.kind: soft, model: AB}
  - name: supply
    path: saturation.vmax
    values: [8.3, 12]
    unit: V
table:
  columns: supply
reference:
  source: thesis Table 6.1 (section 6.5.2)
  unit: deg
  tolerance: 0.1
  cells:
    - {at: {controller: "LQR, hard, Model A", supply: 8.3}, value: 20.9}
    - {at: {controller: "LQR, hard, Model A", supply: 12}, value: 29.1}
    - {at: {controller: "LQG, hard, Model A", supply: 8.3}, value: 20.9}
    - {at: {controller: "LQG, hard, Model A", supply: 12}, value: 29.1}
    - {at: {controller: "Freezing, hard, Model A", supply: 8.3}, value: 20.9}
    - {at: {controller: "Freezing, hard, Model A", supply: 12}, value: 29.2}
    - {at: {controller: "Freezing with EKF, hard, Model A", supply: 8.3}, value: 20.9}
    - {at: {controller: "Freezing with EKF, hard, Model A", supply: 12}, value: 29.2}
    - {at: {controller: "Freezing, soft, Model A", supply: 8.3}, value: 16.8,
       note: &soft "soft constraint, on_solver_failure: stop, double precision (the thesis's
         MATLAB's): the limit is where a step of the 6-state augmented CARE (cond(P) grows
         about as x6^2, past 1e20) has no solution the acceptance rule accepts
         (control/acceptance.py accepts); results/soft-limits/soft-limits.md gives, per cell, this
         limit measured from perturbed starts and with 1 and 2 BLAS threads (a range where
         they differ), the limit with on_solver_failure: hold (the robot's: it falls) and
         what ends its first failing run. The thesis's MATLAB accepted steps past ours, so
         its soft-constraint numbers are not reproduced to 0.1 deg"}
    - {at: {controller: "Freezing, soft, Model A", supply: 12}, value: 22.8,
       note: *soft}
    - {at: {controller: "Freezing with EKF, soft, Model A", supply: 8.3}, value: 14.1,
       note: &ekfsoft "soft constraint with the thesis's EKF for it (A.6.12,
         estimator.form: thesis): the filter on x1..x4 and x6, driven by w and stepped as
         the listing steps it, lags the state while x6 grows by orders of magnitude, and
         its estimated pitch in the feedback drives x6 away (what ends the first failing run
         is in the next note). Stepped as
         the plant (estimator.step: plant) the same filter changes nothing against the run
         without it (docs/guide/thesis-numbers.md)"}
    - {at: {controller: "Freezing with EKF, soft, Model A", supply: 12}, value: 19.3,
       note: *ekfsoft}
    - {at: {controller: "Freezing with EKF, hard, Model B", supply: 8.3}, value: 20.8}
    - {at: {controller: "Freezing with EKF, hard, Model B", supply: 12}, value: 29.1}
    - {at: {controller: "Freezing with EKF, hard, Model AB", supply: 8.3}, value: 20.8}
    - {at: {controller: "Freezing with EKF, hard, Model AB", supply: 12}, value: 29.1}
    - {at: {controller: "Freezing with EKF, soft, Model B", supply: 8.3}, value: 14.1,
       note: *ekfsoft}
    - {at: {controller: "Freezing with EKF, soft, Model B", supply: 12}, value: 19.5,
       note: *ekfsoft}
    - {at: {controller: "Freezing with EKF, soft, Model AB", supply: 8.3}, value: 14.3,
       note: &ekfsoftab "soft constraint with the thesis's EKF for it (A.6.12,
         estimator.form: thesis), Model AB switched as the printed Gyroboy_Nonlinear_Model_5s
         does (Model A for |x3| <= 10 deg, else B): 14.6 deg, 0.3 above the thesis's 14.3
         (also in its text, 6.5.2); 14.7 deg ends as the other EKF-soft cells do (x6 runs
         away, controller failure at 0.33 s), and in double precision the limit is 14.6 too.
         The same switch gives the thesis's 19.7 deg at 12 V and 13.0 deg with the +10 % mass
         and height (Table 6.6); a 7 deg switch (model.switch_angle: 7, the 'Model AB7' named
         in the model function of A.6.3) gives 14.3 here but 19.5 and 12.9 there, 5 deg gives
         14.2 here. The cause is not found"}
    - {at: {controller: "Freezing with EKF, soft, Model AB", supply: 12}, value: 19.7,
       note: *ekfsoft}
