name: Thesis Table 6.1 - maximum initial pitch with input constraints 8.3 V and 12 V
description: >
  The EV3 robot (Table 4.1) with its own motor, supplied at 8.3 V (the brick's battery)
  or at 12 V (the motor's rated voltage), hard (eq. 5.10) and soft (eq. 6.7-6.18) input
  constraints, Models A, B and AB.
base: bases/twr-ev3.yaml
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
        set: {controller.kind: freezing-ekf, saturation.kind: hard, model: A}
      - label: Freezing, soft, Model A
        set: {controller.kind: freezing, saturation.kind: soft, model: A}
      - label: Freezing with EKF, soft, Model A
        set: {controller.kind: freezing-ekf, saturation.kind: soft, model: A}
      - label: Freezing with EKF, hard, Model B
        set: {controller.kind: freezing-ekf, saturation.kind: hard, model: B}
      - label: Freezing with EKF, hard, Model AB
        set: {controller.kind: freezing-ekf, saturation.kind: hard, model: AB}
      - label: Freezing with EKF, soft, Model B
        set: {controller.kind: freezing-ekf, saturation.kind: soft, model: B}
      - label: Freezing with EKF, soft, Model AB
        set: {controller.kind: freezing-ekf, saturation.kind: soft, model: AB}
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
       note: &soft "soft constraint: every twrctl run above its limit ends in a Riccati (CARE)
         failure of the 6-state augmented model once the constraint state x6 has grown
         past about 1e6 V (within 0.1 s of the start), not in the robot falling; the
         thesis's MATLAB kept solving with x6 near 2.3e18 (Fig. 6.45). This limit is set
         by the solver, not by the dynamics (for Model A at 8.3 V the thesis's own script
         stops at 13.8 deg in Octave, an independent scipy implementation at 16.2 deg,
         the thesis prints 16.8 deg), so soft-constraint cells are not reproducible to
         0.1 deg"}
    - {at: {controller: "Freezing, soft, Model A", supply: 12}, value: 22.8,
       note: *soft}
    - {at: {controller: "Freezing with EKF, soft, Model A", supply: 8.3}, value: 14.1,
       note: *soft}
    - {at: {controller: "Freezing with EKF, soft, Model A", supply: 12}, value: 19.3,
       note: *soft}
    - {at: {controller: "Freezing with EKF, hard, Model B", supply: 8.3}, value: 20.8}
    - {at: {controller: "Freezing with EKF, hard, Model B", supply: 12}, value: 29.1}
    - {at: {controller: "Freezing with EKF, hard, Model AB", supply: 8.3}, value: 20.8}
    - {at: {controller: "Freezing with EKF, hard, Model AB", supply: 12}, value: 29.1}
    - {at: {controller: "Freezing with EKF, soft, Model B", supply: 8.3}, value: 14.1,
       note: *soft}
    - {at: {controller: "Freezing with EKF, soft, Model B", supply: 12}, value: 19.5,
       note: *soft}
    - {at: {controller: "Freezing with EKF, soft, Model AB", supply: 8.3}, value: 14.3,
       note: *soft}
    - {at: {controller: "Freezing with EKF, soft, Model AB", supply: 12}, value: 19.7,
       note: *soft}
