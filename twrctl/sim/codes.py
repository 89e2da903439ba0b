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

# What a compiled loop returns to its driver (one family: compared, never combined).
ST_CONTINUE = 0  # inside a loop: the step goes on (never returned by a loop)
ST_DONE = 1  # the run reached its end
ST_DIVERGED = 2  # a state left its bound or became non-finite
ST_UNSETTLED = 3  # left the settling band inside the judged window (stop_early)
ST_NEED_CARE = 4  # the controller's CARE needs the robust solver
ST_NEED_K5 = 5  # the soft constraint's K5-helper CARE needs the robust solver
ST_NEED_KALMAN = 6  # the Kalman filter's CARE needs the robust solver
ST_NEED_DARE = 7  # the sampled loop asks its driver for a tick's discrete gain

EST_NONE = 0
EST_KALMAN = 1  # fixed gain from the linearised model (LQG, eq. 5.11-5.16)
EST_EKF = 2  # gain re-solved for A4(x) at every step (eq. 6.19-6.24)
# the EKF of the soft constraint as A.6.12 builds it: 5 states [x1..x4, x6], input w
EST_EKF_X6 = 3
EST = {"none": EST_NONE, "kalman": EST_KALMAN, "ekf": EST_EKF}
