"""A robot run: its log (states, voltage, loop timing) and its replay against the model.

Takes a run log (``path``, ``header``, ``data`` columns, ``reason``, as
:func:`twrctl.deploy.runlog.read_log` returns it) or a replay (``log``, ``t``,
``measured``, ``predicted``, ``rms``, as :func:`twrctl.deploy.replay.replay` returns it).
"""
from __future__ import annotations

from pathlib import Path

from .figures import legend_right, new_figure, save_figure, suptitle


def plot_log(log, png) -> Path:
    """States, voltage and loop timing of one run, as a picture (format from the suffix)."""
    return save_figure(log_figure(log), png, dpi=100)


def log_figure(log):
    """The figure of :func:`plot_log` (legends beside the axes, never over the data)."""
    d = log.data
    t = d["t"]
    fig = new_figure(9.5, 9)
    ax = fig.subplots(4, 1, sharex=True)
    ax[0].plot(t, d["pitch_deg"], label="pitch [deg]")
    ax[0].plot(t, d["rate_deg_s"] / 10, label="pitch rate [10 deg/s]", lw=0.8)
    ax[1].plot(t, d["wheel_deg"], label="wheel [deg]")
    ax[1].plot(t, d["wheel_rate_deg_s"] / 10, label="wheel rate [10 deg/s]", lw=0.8)
    ax[2].plot(t, d["u_v"], label="u [V]")
    ax[2].plot(t, d["battery_v"], label="battery [V]")
    ax[3].plot(t, d["dt"] * 1e3, label="dt [ms]", lw=0.8)
    ax[3].plot(t, d["busy"] * 1e3, label="busy [ms]", lw=0.8)
    if log.header.get("period_s"):
        ax[3].axhline(log.header["period_s"] * 1e3, color="k", ls=":", label="period")
    for a in ax:
        legend_right(a)
        a.grid(alpha=0.3)
    ax[-1].set_xlabel("time [s]")
    sha = str(log.header.get("table_sha256", ""))[:12]
    suptitle(fig, f"{log.path.name}: table {sha}, stop: {log.reason}", fontsize=10)
    return fig


def plot_replay(rep, png, compared) -> Path:
    """Measured against predicted signals (``compared``: ``(key, axis label)`` pairs), with
    their RMS difference."""
    fig = new_figure(9.5, 7.5)
    ax = fig.subplots(len(compared), 1, sharex=True)
    for a, (key, label) in zip(ax, compared):
        a.plot(rep.t, rep.measured[key], label="measured (robot)", lw=1.0)
        a.plot(rep.t, rep.predicted[key], label="predicted (replay)", lw=1.0, ls="--")
        a.set_ylabel(label)
        a.set_title(f"RMS difference {rep.rms[key]:.3g}", fontsize=9, loc="right")
        a.grid(alpha=0.3)
        legend_right(a)  # beside the axes, never over the data
    ax[-1].set_xlabel("time since the motors started [s]")
    suptitle(fig, f"{rep.log.path.name}: measured vs replayed (logged dt, battery, start)",
             fontsize=10)
    return save_figure(fig, png)
