"""Integer codes shared by the compiled kernel and its Python driver."""

# the built-in plants' codes in the registry (models/registry.py: registry.code(name))
PLANT_TWR = 0
PLANT_CARTPOLE = 1

CTRL_LQR = 0  # fixed gain
CTRL_LQR_SDC_B = 1  # K(x) = R^-1 B(x)' P_lin (the thesis's cart-pole LQR closed loop)
CTRL_FREEZING = 2  # SDRE: CARE for A(x), B(x) at every step
CTRL = {"lqr": CTRL_LQR, "lqr-sdc-b": CTRL_LQR_SDC_B, "freezing": CTRL_FREEZING}

SAT_NONE = 0
SAT_HARD = 1

INTEG_EULER = 0
INTEG_RK4 = 1

ST_DONE = 0
ST_NEED_CARE = 1
ST_DIVERGED = 2
ST_UNSETTLED = 3

(MET_PEAK_PITCH, MET_PEAK_RATE, MET_PEAK_POS, MET_PEAK_UCMD, MET_PEAK_UAPP,
 MET_LAST_UNSETTLED, MET_WIN_PITCH, MET_WIN_RATE, MET_LAST_STEP, MET_DIVERGED_STEP,
 MET_PEAK_X6) = range(11)
N_METRICS = 11

ST_NEED_K5 = 11  # the soft constraint's K5-helper CARE needs the robust solver
ST_NEED_KALMAN = 4

EST_NONE = 0
EST_KALMAN = 1  # fixed gain from the linearised model (LQG, eq. 5.11-5.16)
EST_EKF = 2  # gain re-solved for A4(x) at every step (eq. 6.19-6.24)
EST = {"none": EST_NONE, "kalman": EST_KALMAN, "ekf": EST_EKF}

# integer configuration of the kernel
(CI_PLANT, CI_CTRL, CI_FORM, CI_SAT, CI_INTEG, CI_GAIN_LAG, CI_THESIS_INT, CI_CLAMP,
 CI_ROBUST_ONLY, CI_STOP_EARLY, CI_SOFT, CI_PHI_VAR, CI_K5_MODE, CI_EST, CI_EST_AT_TRUE,
 CI_REC_EVERY, CI_N_STEPS, CI_I_WIN, CI_MAXIT, CI_GAIN_AT_TRUE, CI_EST_DUAL) = range(21)
N_CI = 21
# float configuration
(CF_SWITCH, CF_VMAX, CF_DT, CF_TOL, CF_PITCH_TOL, CF_RATE_TOL, CF_BOUND, CF_RA,
 CF_R11, CF_X6_BOUND) = range(10)
N_CF = 10
