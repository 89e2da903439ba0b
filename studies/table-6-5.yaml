name: Thesis Table 6.5 - maximum initial pitch, Maxon EC 60 flat 48 V motor
description: >
  Model A with the Maxon EC 60 flat motor (Table 6.4; the code's values of appendix
  A.5.4: Rm = 1.1 ohm, Kt = Kb = 0.113, Jm = 8.35e-5 kg m^2, body mass +0.55 kg) at its
  48 V supply, hard and soft input constraints.
base: bases/twr-ev3.yaml
set:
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
        set: {controller.kind: freezing-ekf, saturation.kind: hard}
      - label: Freezing, soft
        set: {controller.kind: freezing, saturation.kind: soft}
      - label: Freezing with EKF, soft
        set: {controller.kind: freezing-ekf, saturation.kind: soft}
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
       note: &soft "soft constraint: every twrctl run above its limit ends in a Riccati (CARE)
         failure of the 6-state augmented model once the constraint state x6 has grown
         past about 1e6 V (within 0.1 s of the start), not in the robot falling; the
         thesis's MATLAB kept solving with x6 near 2.3e18 (Fig. 6.45). This limit is set
         by the solver, not by the dynamics (for Model A at 8.3 V the thesis's own script
         stops at 13.8 deg in Octave, an independent scipy implementation at 16.2 deg,
         the thesis prints 16.8 deg), so soft-constraint cells are not reproducible to
         0.1 deg"}
    - {at: {controller: "Freezing with EKF, soft"}, value: 86.2,
       note: *soft}
