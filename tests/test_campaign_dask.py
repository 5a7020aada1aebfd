"""Campaign executors: a real Dask LocalCluster (2 worker processes on 127.0.0.1), the local pool,
and a worker killed mid-campaign (SPEC 6b; issue 16).

Same records: every run's outcome fields and its complete sim options agree between the
executors for the same seeds (only wall time, finish time and worker differ).
"""

import json
import os
import signal

import pytest

from testbed.campaign.plan import CampaignSettings, build_plan, record_key
from testbed.campaign.runner import run_campaign
from testbed.campaign.store import load_records
from testbed.cli import main

distributed = pytest.importorskip("distributed")  # a dependency (pyproject); skipped only outside setup.sh

SAME = ("id", "status", "completed", "completion_time_s", "fuel_pct", "final_position_error_m",
        "final_attitude_error_deg", "max_rate_deg_s", "sim_options", "settling", "code")
ARGV = ["campaign", "--controller", "pd-mix", "--sizes", "1", "--duration", "60", "--seeds", "2", "--json"]


def _outcomes(d) -> dict:
    recs = load_records(d)
    assert len(recs) == len({record_key(r) for r in recs}), "a run written twice"
    return {r["id"]: {k: r.get(k) for k in SAME} for r in recs}


@pytest.fixture(scope="module")
def cluster():
    c = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                 dashboard_address="127.0.0.1:0")
    try:
        yield c
    finally:
        c.close()


def test_dask_cluster_gives_the_same_records_as_the_local_pool(cluster, tmp_path, capsys):
    assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
    assert main([*ARGV, "--jobs", "2", "--out", str(tmp_path / "local")]) == 0
    local = json.loads(capsys.readouterr().out)
    assert main([*ARGV, "--executor", "dask", "--scheduler", cluster.scheduler_address,
                 "--out", str(tmp_path / "dask")]) == 0
    dask = json.loads(capsys.readouterr().out)
    assert local["runs"]["ran"] == dask["runs"]["ran"] == 48 and dask["workers"] == 2
    a, b = _outcomes(tmp_path / "local"), _outcomes(tmp_path / "dask")
    assert len(a) == 48 and a == b
    workers = {r["worker"] for r in load_records(tmp_path / "dask")}
    assert len(workers) == 2 and all(int(w.rsplit(":", 1)[1]) != os.getpid() for w in workers)
    assert local["by_size"] == dask["by_size"]
    # resumable across executors: the local pool finds nothing left to do in the Dask run's file
    assert main([*ARGV, "--jobs", "2", "--out", str(tmp_path / "dask")]) == 0
    assert json.loads(capsys.readouterr().out)["runs"]["skipped_existing"] == 48


def test_killing_a_dask_worker_mid_campaign_loses_no_record(cluster, tmp_path):
    """SIGKILL to a worker process that is running a run: the scheduler runs it again on a
    worker that lives; every run recorded once."""
    s = CampaignSettings(controller="pd-mix", duration_s=300)
    specs = build_plan(s, (1, 2), ("representative",))  # 1 + 7 class representatives, ~0.4 s each
    client = distributed.Client(cluster.scheduler_address)
    killed = {}

    def progress(done, total, rec):
        if killed:
            return
        busy = {w: ts for w, ts in client.processing().items() if ts}
        pids = client.run(os.getpid)
        w = next(iter(busy))
        killed.update(worker=w, pid=pids[w], running=len(busy[w]), done_before=done)
        os.kill(pids[w], signal.SIGKILL)

    try:
        res = run_campaign(s, specs, tmp_path, executor="dask", scheduler=cluster.scheduler_address,
                           progress=progress)
    finally:
        client.close()
    assert killed and killed["running"] >= 1 and killed["done_before"] < len(specs)
    recs = load_records(tmp_path)
    assert (res.ran, res.errors, len(recs)) == (len(specs), 0, len(specs))
    assert {record_key(r) for r in recs} == {sp.key for sp in specs}
    assert all(r["status"] == "ok" and r["fuel_pct"] > 0 for r in recs)


def test_killing_a_local_pool_worker_retries_only_its_run(tmp_path):
    s = CampaignSettings(controller="pd-mix", duration_s=300)
    specs = build_plan(s, (1, 2), ("representative", "reverse"))
    seen = {}

    def on_start(ex):
        seen["ex"] = ex

    def progress(done, total, rec):
        if done == 1:
            busy = seen["ex"].busy_pids  # 15 runs are still to do: a worker is inside one
            seen["pid"] = busy[0]
            os.kill(seen["pid"], signal.SIGKILL)

    res = run_campaign(s, specs, tmp_path, jobs=2, progress=progress, on_start=on_start)
    recs = load_records(tmp_path)
    assert (res.ran, res.errors, res.retried, res.duplicates) == (16, 0, 1, 0)
    assert seen["ex"].replaced == 1 and len(recs) == 16
    assert {record_key(r) for r in recs} == {sp.key for sp in specs}
    # The killed process delivers nothing after its death. It may have sent one result just before
    # the kill that the pool had not read yet (it was still listed busy): that run was done and is
    # recorded once; the run it held next is the retried one. So at most one record after the first
    # is its own (the CI dry run on 9bb5aa2 hit exactly that race with the stricter "none").
    assert sum(r["worker"].endswith(f":{seen['pid']}") for r in recs[1:]) <= 1


def test_dask_local_cluster_through_the_cli(tmp_path, capsys):
    argv = ["campaign", "--controller", "pd-mix", "--sizes", "1", "--maneuvers", "representative", "--duration",
            "30", "--out", str(tmp_path / "dl"), "--json"]
    assert main([*argv, "--executor", "dask-local", "--workers", "2"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert (s["executor"], s["workers"], s["runs"]["ran"]) == ("dask-local", 2, 12)
    assert main([*argv, "--jobs", "1", "--out", str(tmp_path / "one")]) == 0
    capsys.readouterr()
    assert _outcomes(tmp_path / "dl") == _outcomes(tmp_path / "one")


class _DiesOnSend:
    """A worker's pipe whose process is killed as the next run is sent to it (the worker died
    after its last result and before the pool noticed): the send raises BrokenPipeError."""

    def __init__(self, conn, pid):
        self._conn, self._pid = conn, pid

    def send(self, obj):
        os.kill(self._pid, signal.SIGKILL)
        raise BrokenPipeError(32, "Broken pipe")

    def __getattr__(self, name):
        return getattr(self._conn, name)


def test_a_run_sent_to_a_worker_that_just_died_is_lost_not_an_error():
    """The run handed to a dead worker ends as WorkerLost (the runner re-submits it), not as that
    run's error; the worker is replaced and the next run goes through (before the fix the
    BrokenPipeError was the run's own exception, recorded as an error)."""
    from testbed.campaign.executors import LocalPool

    pool = LocalPool(1)
    try:
        assert pool.submit(abs, -3).result(timeout=30) == 3
        w = pool._pool[0]
        w.conn = _DiesOnSend(w.conn, w.proc.pid)
        exc = pool.submit(abs, -4).exception(timeout=30)
        assert pool.lost(exc), repr(exc)
        assert pool.replaced == 1
        assert pool.submit(abs, -5).result(timeout=30) == 5
    finally:
        pool.shutdown()
