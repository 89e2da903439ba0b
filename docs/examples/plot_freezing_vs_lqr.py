"""
Freezing control against LQR from 20 degrees
============================================

The thesis's EV3 robot, hard 8.3 V saturation, started at 20 deg of pitch: the fixed
LQR gain (designed on the linearisation at the upright, eq. 4.66) and freezing control
(the CARE solved at every step on the state-dependent model A(x), B(x), eq. 5.5). Both
stabilise it; the voltages the motors get show how differently.
"""
import matplotlib.pyplot as plt
import numpy as np

import twrctl

runs = {kind: twrctl.simulate(f"example:thesis/twr-ev3-{kind}-hard-8v3",
                              set={"initial.pitch": 20, "simulation.duration": 3})
        for kind in ("lqr", "freezing-A")}

fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
for kind, sim in runs.items():
    ax1.plot(sim.t, np.degrees(sim.states["pitch"]), label=f"{kind}: {sim.verdict.outcome}")
    ax2.plot(sim.t, sim.inputs["left_motor"], label=kind)
    print(f"{kind:>10}: {sim.verdict.outcome}, settling time "
          f"{sim.metrics['settling_time_s']:.3f} s, peak voltage {sim.metrics['peak_u_V']:.2f} V")
ax1.set_ylabel("pitch [deg]")
ax2.set_ylabel("left motor [V]")
ax2.set_xlabel("time [s]")
ax1.legend()
fig.tight_layout()
