"""
Freezing control against LQR from 60 degrees
============================================

The thesis's EV3 robot without an input limit, started at 60 deg of pitch: the fixed
LQR gain (designed on the linearisation at the upright, eq. 4.66; it stabilises up to
65.7 deg) and freezing control (the CARE solved at every step on the state-dependent
model A(x), B(x), eq. 5.5; up to 87.2 deg). The verdicts, settling times and peak
voltages are printed as computed; the figure shows the pitch and the left motor's
voltage.
"""
import matplotlib.pyplot as plt
import numpy as np

import twrctl

runs = {kind: twrctl.simulate(f"example:thesis/twr-ev3-{kind}",
                              set={"initial.pitch": 60, "simulation.duration": 6})
        for kind in ("lqr", "freezing-A")}

fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
for kind, sim in runs.items():
    ax1.plot(sim.t, np.degrees(sim.states["pitch"]), label=f"{kind}: {sim.verdict.outcome}")
    ax2.plot(sim.t, sim.inputs["left_motor"], label=kind)
    print(f"{kind:>10}: {sim.verdict.outcome}, settling time "
          f"{sim.metrics['settling_time_s']:.3f} s, peak voltage {sim.metrics['peak_u_V']:.1f} V")
ax1.set_ylabel("pitch [deg]")
ax2.set_ylabel("left motor [V]")
ax2.set_xlabel("time [s]")
ax1.legend()
fig.tight_layout()
