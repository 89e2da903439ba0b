"""A real Dask cluster on loopback: studies and maps equal the local executor's,
lost workers and failing tasks are retried, and a bad scheduler is one message."""
from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

distributed = pytest.importorskip("distributed")
import cloudpickle  # noqa: E402  (comes with distributed)

from twrctl.analysis import roa  # noqa: E402
from twrctl.analysis import study as st  # noqa: E402
from twrctl.analysis.cache import CellCache  # noqa: E402
from twrctl.analysis.executors import (DaskExecutor, ExecutorError, LocalExecutor,  # noqa: E402
                                       TaskFailure)
from twrctl.cli.main import app  # noqa: E402
from twrctl.io.schema.scenario import load  # noqa: E402

# the helpers below travel to the workers by value (this module is not importable there)
cloudpickle.register_pickle_by_value(sys.modules[__name__])

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios" / "thesis" / "twr-ev3-freezing-A.yaml"


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  # the scheduler's HTTP routes too stay on loopback
                                  scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                                  silence_logs=40) as lc:
        with distributed.Client(lc, set_as_default=False) as client:
            client.wait_for_workers(2, timeout=60)
            yield lc, client


def _study(tmp_path):
    doc = {"name": "dask study", "base": str(ROOT / "studies" / "bases" / "twr-ev3.yaml"),
           "set": {"simulation.duration": 3},
           "compute": {"kind": "max_angle", "coarse_step": 10},
           "axes": [{"name": "ctrl", "cases": [
                        {"label": "LQR", "set": {"controller.kind": "lqr"}},
                        {"label": "bad", "set": {"controller.kind": "nope"}}]},
                    {"path": "saturation.vmax", "values": [6, 8.3, 12]}]}
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(doc))
    return st.load_study(p)


def test_study_on_dask_equals_local(cluster, tmp_path):
    _, client = cluster
    s = _study(tmp_path)
    with CellCache(tmp_path / "local") as c:
        local = st.run_study(s, LocalExecutor(1), c)
    ex = DaskExecutor(client=client)
    assert ex.workers == 2
    with CellCache(tmp_path / "dask") as c:
        remote = st.run_study(s, ex, c)
        assert len(c) == 3  # streamed into the cache; errors are not cached
    assert remote.executor == "dask" and remote.computed == 3
    for a, b in zip(local.records, remote.records):
        assert a["status"] == b["status"]
        if a["status"] == "ok":
            assert a["value"] == b["value"] and a["trials"] == b["trials"]


def test_roa_on_dask_equals_local(cluster, tmp_path):
    _, client = cluster
    sc = load(SCEN, ["simulation.duration=3", "saturation.kind=hard"])
    grid = ([-20.0, 0.0, 20.0, 40.0], [-150.0, 0.0, 150.0])
    with CellCache(tmp_path / "a") as c:
        a = roa.roa_map(sc, *grid, LocalExecutor(1), c)
    with CellCache(tmp_path / "b") as c:
        b = roa.roa_map(sc, *grid, DaskExecutor(client=client), c)
    assert np.array_equal(a.verdict, b.verdict)
    assert np.allclose(a.time_s, b.time_s, equal_nan=True)
    assert (b.verdict == 0).any() and (b.verdict != 0).any()


def _die_once(marker: str, x: int) -> int:
    """Kill the worker process running this the first time (a lost worker)."""
    if x == 0 and not os.path.exists(marker):
        open(marker, "w").close()
        os.kill(os.getpid(), signal.SIGKILL)
    return 10 * x


def _fail_once(marker: str, x: int) -> int:
    if not os.path.exists(marker):
        open(marker, "w").close()
        raise RuntimeError("transient failure")
    return x + 1


def test_lost_worker_tasks_are_retried(cluster, tmp_path):
    _, client = cluster
    marker = str(tmp_path / "died")
    ex = DaskExecutor(client=client, retries=2)
    out = dict(ex.run(_die_once, [(marker, x) for x in range(4)]))
    assert os.path.exists(marker)  # a worker really died mid-task
    assert out == {0: 0, 1: 10, 2: 20, 3: 30}
    client.wait_for_workers(2, timeout=60)  # the nanny brought it back


def test_failing_task_retried_then_reported(cluster, tmp_path):
    _, client = cluster
    marker = str(tmp_path / "failed")
    assert dict(DaskExecutor(client=client, retries=1).run(_fail_once, [(marker, 1)])) == {0: 2}
    (tmp_path / "failed").unlink()
    res = dict(DaskExecutor(client=client, retries=0).run(_fail_once, [(marker, 1)]))
    assert isinstance(res[0], TaskFailure) and "transient failure" in res[0].error


def test_local_pool_survives_a_lost_worker(tmp_path):
    marker = str(tmp_path / "died")
    out = dict(LocalExecutor(2).run(_die_once, [(marker, x) for x in range(4)]))
    assert os.path.exists(marker)
    assert out == {0: 0, 1: 10, 2: 20, 3: 30}


def test_cli_study_over_a_scheduler_file(cluster, tmp_path):
    lc, _ = cluster
    sched = tmp_path / "scheduler.json"
    import json
    sched.write_text(json.dumps({"address": lc.scheduler_address}))
    s = _study(tmp_path)
    res = CliRunner().invoke(app, ["study", s.source, "--executor", "dask",
                                   "--scheduler-file", str(sched), "-o", str(tmp_path / "o"),
                                   "--cache", str(tmp_path / "c")])
    assert res.exit_code == 0, res.output
    assert "dask worker(s)" in res.output
    assert (tmp_path / "o.md").exists()


def test_unreachable_scheduler_is_one_message(tmp_path):
    with pytest.raises(ExecutorError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        DaskExecutor("tcp://127.0.0.1:9", timeout=2)
    with pytest.raises(ExecutorError, match="does not exist"):
        DaskExecutor(scheduler_file=str(tmp_path / "nope.json"))
    res = CliRunner().invoke(app, ["roa", str(SCEN), "--pitch", "0:10:10", "--rate", "0:0:1",
                                   "--executor", "dask", "--scheduler", "tcp://127.0.0.1:9",
                                   "-j", "2"])
    assert res.exit_code == 2 and "-j/--jobs sizes a local cluster" in res.output
    res = CliRunner().invoke(app, ["roa", str(SCEN), "--pitch", "0:1:1", "--executor", "foo",
                                   "--rate", "0:0:1"])
    assert res.exit_code == 2 and "'foo' is not one of" in res.output


def test_dask_without_a_scheduler_starts_a_local_cluster_of_j_workers(tmp_path):
    out = tmp_path / "r.h5"
    res = CliRunner().invoke(app, ["roa", str(SCEN), "--pitch", "0:10:10", "--rate", "0:0:1",
                                   "--executor", "dask", "-j", "2", "-o", str(out),
                                   "--no-cache", "--json"])
    assert res.exit_code == 0, res.output
    assert "started a local Dask cluster of 2 worker process(es) at tcp://127.0.0.1:" \
        in res.output
    doc = json.loads(res.stdout.strip().splitlines()[-1])
    assert doc["maps"][0]["computed"] == 2 and out.exists()
