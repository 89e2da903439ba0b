"""Integer codes shared by the compiled loops and their Python drivers.

The control law's codes are derived here, in one place, from its description
(:class:`twrctl.sim.law.ControlLaw`): :func:`kernel_codes` for the exact loop's kernel,
:func:`tick_mode` for the sampled loop.
"""
from ..models import kinds

# the built-in plants' codes in the registry (models/registry.py: registry.code(name))
PLANT_TWR = 0
PLANT_CARTPOLE = 1

# how the exact loop has its gain at each step (kinds.GAINS; the numbers name the
# compiled kernels' cache entries, so they stay)
CTRL_LQR = 0  # fixed gain
CTRL_LQR_SDC_B = 1  # K(x) = R^-1 B(x)' P_lin (the thesis's cart-pole LQR closed loop)
CTRL_FREEZING = 2  # SDRE: CARE for A(x), B(x) at every step
CTRL = {kinds.FIXED: CTRL_LQR, kinds.SDC_B: CTRL_LQR_SDC_B, kinds.CARE: CTRL_FREEZING}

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
EST = {"none": EST_NONE, "kalman": EST_KALMAN, "ekf": EST_EKF, "ekf-x6": EST_EKF_X6}

# where the sampled loop's gain comes from at a tick
MODE_FIXED = 0  # the fixed gain
MODE_TABLE = 1  # gains from a lookup table
MODE_EXACT = 2  # frozen-model CARE solved at every tick
MODE_EXACT_DISCRETE = 3  # the DARE of the frozen model's zero-order hold, every tick


def kernel_codes(law) -> tuple[int, bool, int]:
    """(ctrl, soft, est) of the exact loop's kernel for a
    :class:`~twrctl.sim.law.ControlLaw`."""
    return CTRL[law.gain], bool(law.soft), EST[law.estimator]


def tick_mode(law) -> int | None:
    """The sampled loop's ``MODE_*`` for a :class:`~twrctl.sim.law.ControlLaw` (None:
    the law does not run there)."""
    if law.table:
        return MODE_TABLE
    if law.gain == kinds.FIXED:
        return MODE_FIXED
    if law.gain == kinds.CARE:
        return MODE_EXACT_DISCRETE if law.discrete else MODE_EXACT
    return None
