"""Integer codes shared by the compiled kernel and its Python driver."""

PLANT_TWR = 0
PLANT_CARTPOLE = 1

CTRL_LQR = 0  # fixed gain
CTRL_LQR_SDC_B = 1  # K(x) = R^-1 B(x)' P_lin (the thesis's cart-pole LQR closed loop)
CTRL_FREEZING = 2  # SDRE: CARE for A(x), B(x) at every step

SAT_NONE = 0
SAT_HARD = 1

INTEG_EULER = 0
INTEG_RK4 = 1

ST_DONE = 0
ST_NEED_CARE = 1
ST_DIVERGED = 2
ST_UNSETTLED = 3

(MET_PEAK_PITCH, MET_PEAK_RATE, MET_PEAK_POS, MET_PEAK_UCMD, MET_PEAK_UAPP,
 MET_LAST_UNSETTLED, MET_WIN_PITCH, MET_WIN_RATE, MET_LAST_STEP, MET_DIVERGED_STEP) = range(10)
N_METRICS = 10
