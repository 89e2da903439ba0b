"""Run logs of the on-robot program: read them (the figure is :mod:`twrctl.report.runlog`).

A log is CSV: ``# twrctl-ev3-log 1 {header json}``, the column names, one row
per loop (t, dt, late, busy [s]; pitch [deg], rate [deg/s], wheel [deg],
wheel rate [deg/s], x5 [rad s], u [V], duty [%], battery [V], raw gyro
[deg/s], tracked gyro offset [deg/s]; format 2: body [s], the previous loop's
whole body), ``# note {json}`` lines (a mean period
off the design) and ``# stop {json}`` with the reason the run ended (none
when the run was killed: brickrun's stop button sends SIGKILL).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import DeployError

MAGIC = "# twrctl-ev3-log "
VERSIONS = ("1", "2")  # 2: the body column (the previous loop's whole body [s])


@dataclass
class RunLog:
    path: Path
    header: dict
    data: dict[str, np.ndarray]
    stop: dict | None
    notes: list[dict] = field(default_factory=list)

    @property
    def reason(self) -> str:
        return (self.stop or {}).get("reason", "unknown (the log has no stop line)")

    def summary(self) -> dict:
        d = self.data
        n = len(d["t"])
        dt = d["dt"][1:] if n > 1 else np.zeros(0)
        return {"log": str(self.path), "loops": n, "duration_s": float(d["t"][-1]) if n else 0.0,
                "stop": self.stop, "table_sha256": self.header.get("table_sha256"),
                "period_s": self.header.get("period_s"),
                "dt_mean_ms": float(dt.mean() * 1e3) if dt.size else None,
                "dt_max_ms": float(dt.max() * 1e3) if dt.size else None,
                "busy_mean_ms": float(d["busy"].mean() * 1e3) if n else None,
                "busy_max_ms": float(d["busy"].max() * 1e3) if n else None,
                "peak_pitch_deg": float(np.abs(d["pitch_deg"]).max()) if n else None,
                "period_warnings": len(self.notes)}


def read_log(path: str | Path) -> RunLog:
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise DeployError(f"{path}: cannot read the run log ({exc.strerror})") from None
    head = lines[0][len(MAGIC):].split(" ", 1) if lines and lines[0].startswith(MAGIC) else []
    if len(head) != 2 or head[0] not in VERSIONS:
        raise DeployError(f"{path}: not a twrbalance run log (format {', '.join(VERSIONS)})")
    header = json.loads(head[1])
    cols = lines[1].split(",")
    stop = None
    rows, notes = [], []
    for ln in lines[2:]:
        if ln.startswith("# stop "):
            stop = json.loads(ln[len("# stop "):])
        elif ln.startswith("# note "):
            notes.append(json.loads(ln[len("# note "):]))
        elif ln and not ln.startswith("#"):
            rows.append([float(v) for v in ln.split(",")])
    arr = np.array(rows, dtype=float).reshape(-1, len(cols))
    return RunLog(path, header, {c: arr[:, k] for k, c in enumerate(cols)}, stop, notes)
