"""The web console's server (testbed/console) with Starlette's test client: replay of a real
recorded run, operator actions on a real running HIL loop (paced clock), the token rules,
and every bad-input path of `tfr-hil console`."""

from __future__ import annotations

import json
import os
import stat
import threading
import time
from pathlib import Path

import pytest
from starlette.testclient import TestClient

from testbed.cli import main as cli_main
from testbed.console.cli import read_token, write_token
from testbed.console.feed import Feed, load_timeline, split_state
from testbed.console.server import Console, create_app
from testbed.hil import scenario as scn
from testbed.hil.orchestrator import run_hil

TOKEN = "operator-token-for-the-test-0123456789"


def _scenario(**kw):
    # the plant announces an injected failure (the oracle): the console's inject path to the MPC's mask
    return scn.with_overrides(scn.load(None), announce_failures=True, **kw)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A real lockstep HIL run (default scenario, 30 s) whose timeline the replay reads."""
    out = tmp_path_factory.mktemp("console-replay")
    s = run_hil(_scenario(duration_s=30.0), out)
    return out, s


def _timeline(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "timeline.jsonl").read_text().splitlines()]


def test_split_state_euler_and_rates():
    # rest attitude q = (0, 0, 0, 1): all Euler angles 0; 90 deg about z: yaw 90 (3-2-1 sequence)
    s, c = 2 ** -0.5, 2 ** -0.5
    d = split_state([1, 2, 3, 0, 0, 0, 0, 0, s, c, 0.0, 0.0, 0.1])
    assert d["pos"] == [1, 2, 3]
    assert d["att"] == pytest.approx([0.0, 0.0, 90.0])
    assert d["rate"] == pytest.approx([0.0, 0.0, 5.729578], rel=1e-6)  # 0.1 rad/s in deg/s
    d3 = split_state([0.1, 0.2, 0, 0, 3.14159265 / 2, 0.0])
    assert d3["att"] == pytest.approx([90.0])
    with pytest.raises(ValueError, match="13 .6DOF. or 6 .3DOF."):
        split_state([0.0] * 7)


def test_replay_serves_the_recorded_run(finished_run):
    out, s = finished_run
    recs = load_timeline(out / "timeline.jsonl")
    raw = _timeline(out)
    # every sample but the lockstep barrier becomes one view record, in order
    assert len(recs) == sum(not r["key"].startswith("tfr/sync/") for r in raw)
    truth = [r for r in recs if r["key"] == "tfr/plant/truth"]
    assert truth[-1]["ts"] == pytest.approx(30.0)
    assert len(truth[-1]["pos"]) == 3 and len(truth[-1]["att"]) == 3
    plans = [r for r in recs if r["key"] == "tfr/gs/plan"]
    assert len(plans) == s["solver"]["solves"]
    console = Console(Feed(recs), None, replay=True, title="replay")
    with TestClient(create_app(console)) as client:
        page = client.get("/")
        assert page.status_code == 200 and "uPlot.iife.min.js" in page.text
        assert client.get("/static/vendor/uplot/uPlot.iife.min.js").status_code == 200
        assert client.get("/static/console.js").status_code == 200
        meta = client.get("/api/meta").json()
        assert meta["replay"] is True and meta["sat_modes"]["2"] == "MPC"
        assert meta["thruster_states"]["2"] == "FAILED_OFF"
        assert client.get("/api/history").json() == json.loads(json.dumps(recs))
        with client.websocket_connect("/ws") as ws:
            hello = ws.receive_json()
            assert hello["type"] == "hello" and len(hello["history"]) == len(recs)
        # a page from another origin does not get the feed
        from starlette.websockets import WebSocketDisconnect

        with pytest.raises(WebSocketDisconnect):
            with client.websocket_connect("/ws", headers={"origin": "http://evil.example"}) as ws:
                ws.receive_json()
        # a replay takes no action, with or without a token, and says why
        r = client.post("/api/action/pause", headers={"X-Console-Token": TOKEN})
        assert r.status_code == 409 and "replay" in r.json()["result"]
        assert client.get("/api/actions").json()[-1]["status"] == "refused"


def test_timeline_with_a_bad_line_is_a_clear_error(tmp_path):
    (tmp_path / "timeline.jsonl").write_text('{"key": "tfr/plant/clock", "t": 0}\nnot json\n')
    with pytest.raises(ValueError, match=r"timeline.jsonl:2: not a timeline record"):
        load_timeline(tmp_path / "timeline.jsonl")


def test_token_file_is_0600_and_others_refused(tmp_path):
    p = tmp_path / "console.token"
    tok = write_token(p)
    assert stat.S_IMODE(p.stat().st_mode) == 0o600
    assert read_token(p) == tok and len(tok) >= 32
    assert write_token(p) != tok  # a fresh random token each time
    os.chmod(p, 0o644)
    with pytest.raises(ValueError, match="mode 0644; it must be 0600"):
        read_token(p)


@pytest.mark.parametrize("argv, msg", [
    ([], "give --zenoh-connect"),
    (["--replay", "NOPE"], "no timeline.jsonl there"),
    (["--zenoh-connect", "tcp/10.0.0.1:7447"], "loopback only"),
    (["--replay", "X", "--zenoh-connect", "tcp/127.0.0.1:1"], "give no --zenoh-connect"),
    (["--zenoh-connect", "tcp/127.0.0.1:1", "--port", "70000"], "--port must be 0..65535"),
], ids=["nothing", "replay-missing", "not-loopback", "both", "bad-port"])
def test_console_cli_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, msg):
    argv = [str(tmp_path / a) if a in ("NOPE", "X") else a for a in argv]
    extra = ["--out", str(tmp_path / "o")] if "--zenoh-connect" in argv else []
    assert cli_main(["console", *argv, *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and msg in err[0] and "Traceback" not in err[0]


def test_console_cli_refuses_a_readable_token_file(tmp_path, capsys):
    write_token(tmp_path / "console.token")
    os.chmod(tmp_path / "console.token", 0o640)
    assert cli_main(["console", "--zenoh-connect", "tcp/127.0.0.1:1", "--out", str(tmp_path)]) == 2
    assert "must be 0600" in capsys.readouterr().err


def test_actions_are_checked_before_anything_is_sent():
    """Token first, then the body and each parameter (400 naming what is allowed); only then the bus."""
    console = Console(Feed(), TOKEN, connect=[], title="no bus")
    ok = {"X-Console-Token": TOKEN}
    with TestClient(create_app(console)) as client:
        assert client.post("/api/action/inject", content=b"{nope", headers={"X-Console-Token": "x" * 30}
                           ).status_code == 403
        cases = [("inject", b"{nope", "not JSON"), ("inject", b"[9]", "must be a JSON object"),
                 ("inject", b'{"thruster": 9, "mode": "melted"}', "mode must be one of"),
                 ("target", b'{"position": [0]}', "2 (3DOF) or 3 (6DOF)"),
                 ("target", b'{"position": [0, 1, NaN]}', "finite numbers"),
                 ("failures", b'{"failed": [0]}', "thruster ids must be 1..12"),
                 ("failures", b'{"failed": "9"}', "a list of thruster ids"),
                 ("controller", b'{"controller": "magic"}', "controller must be one of"),
                 ("warp", b"{}", "unknown action 'warp'")]
        for name, body, msg in cases:
            r = client.post(f"/api/action/{name}", content=body, headers=ok)
            assert r.status_code == 400 and msg in r.json()["result"], (name, body, r.json())
        r = client.post("/api/action/pause", headers=ok)
        assert r.status_code == 503 and r.json()["result"] == "no bus connection"
        assert [a["status"] for a in client.get("/api/actions").json()] == \
            ["forbidden"] + ["bad-request"] * len(cases) + ["refused"]


# ---------------------------------------------------------------- live, on a running loop
def _wait(pred, timeout, what):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = pred()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_live_actions_on_a_running_paced_loop(tmp_path):
    """Every operator action against the real processes of a paced run (no failure at start):
    each is confirmed by the process that applies it, refused ones say why, all are on the timeline."""
    out = tmp_path / "run"
    sc = _scenario(duration_s=100.0, failed=(), clock_mode="paced", factor=4.0)
    result: dict = {}
    th = threading.Thread(target=lambda: result.update(run_hil(sc, out, console=True)), daemon=True)
    th.start()
    info = _wait(lambda: (out / "console.ready").exists() and json.loads((out / "console.ready").read_text()),
                 90, "the run's console")
    assert stat.S_IMODE(Path(info["token_file"]).stat().st_mode) == 0o600
    console = Console(Feed(), TOKEN, info["zenoh"], title="test")
    ok = {"X-Console-Token": TOKEN}
    lat = {}
    with TestClient(create_app(console)) as client:
        _wait(lambda: any(r["key"] == "tfr/gs/state" for r in console.feed.records), 60, "ground telemetry")
        # token rules: missing and wrong tokens are refused with 403 and recorded
        r = client.post("/api/action/inject", json={"thruster": 9})
        assert r.status_code == 403 and r.json()["result"] == "403 forbidden: missing token"
        r = client.post("/api/action/inject", json={"thruster": 9}, headers={"X-Console-Token": TOKEN[:-1]})
        assert r.status_code == 403 and r.json()["result"] == "403 forbidden: wrong token"
        r = client.post("/api/action/inject", json={"thruster": 13}, headers=ok)
        assert r.status_code == 400 and "thruster must be an id 1..12" in r.json()["result"]
        assert client.post("/api/action/warp", json={}, headers=ok).status_code == 400
        # inject thruster 9: the plant confirms, then the MPC's mask (from the satellite's report) changes
        r = client.post("/api/action/inject", json={"thruster": 9, "mode": "stuck-off"}, headers=ok).json()
        assert r["status"] == "done" and "thruster 9 stuck-off" in r["result"]
        lat["inject"] = r["latency_ms"]
        t_inj = time.monotonic()
        _wait(lambda: any(x["key"] == "tfr/gs/solver" and 9 in x["mask"] for x in console.feed.records),
              20, "the MPC's mask to hold thruster 9")
        lat["inject->MPC mask"] = round((time.monotonic() - t_inj) * 1e3, 1)
        for name, body in (("target", {"position": [0.3, 0.3, 0.25]}), ("failures", {"failed": [9]}),
                           ("failures", {"failed": []})):
            r = client.post(f"/api/action/{name}", json=body, headers=ok).json()
            assert r["status"] == "done", r
            lat[name] = r["latency_ms"]
        _wait(lambda: [x for x in console.feed.records if x["key"] == "tfr/gs/state"][-1]["goal"]["pos"][2] == 0.25,
              10, "the new target in the ground's telemetry")
        # safe mode: commanded (TFR_CONTROLLER_SAFE), acked by the satellite, which then flies its safe
        # mode (the fallback: PD + active set on the pose at entry); "mpc" hands control back
        modes = {v: k for k, v in client.get("/api/meta").json()["sat_modes"].items()}

        def sat_mode():
            return [x for x in console.feed.records if x["key"] == "tfr/gs/state"][-1]["mode"]

        r = client.post("/api/action/safe", json={}, headers=ok).json()
        assert r["status"] == "done" and "satellite: ACCEPTED controller SAFE" in r["result"], r
        lat["safe"] = r["latency_ms"]
        _wait(lambda: sat_mode() == int(modes["SAFE_FALLBACK"]), 30, "the satellite in safe mode")
        r = client.post("/api/action/mpc", json={}, headers=ok).json()
        assert r["status"] == "done" and "satellite: ACCEPTED controller MPC" in r["result"], r
        _wait(lambda: sat_mode() == int(modes["MPC"]), 30, "the satellite back on ground schedules")
        # pause: the plant holds its clock (no period runs), resume: it goes on
        r = client.post("/api/action/pause", json={}, headers=ok).json()
        assert r["status"] == "done", r
        lat["pause"] = r["latency_ms"]
        t_p = console.feed.vm.t_now
        time.sleep(1.5)  # held for 6 periods of a running clock at factor 4
        r = client.post("/api/action/resume", json={}, headers=ok).json()
        assert r["status"] == "done"
        lat["resume"] = r["latency_ms"]
        _wait(lambda: console.feed.vm.t_now > t_p, 10, "the clock to run again")
        # switch to the on-board piecewise planner: the ground applies it, the satellite acknowledges
        # the selection (TFR_COMMAND_ACK) and reports mode LOCAL
        r = client.post("/api/action/controller", json={"controller": "piecewise"}, headers=ok).json()
        assert r["status"] == "done" and "satellite: ACCEPTED controller PIECEWISE" in r["result"], r
        lat["controller"] = r["latency_ms"]
        _wait(lambda: sat_mode() == int(modes["LOCAL"]), 30, "the satellite flying its on-board controller")
        # between the plant's "paused" and "resumed" events no period ran: no clock or truth sample
        recs = console.feed.records
        i_p = next(i for i, x in enumerate(recs) if x["key"] == "tfr/plant/event" and x.get("type") == "paused")
        i_r = next(i for i, x in enumerate(recs) if x["key"] == "tfr/plant/event" and x.get("type") == "resumed")
        assert recs[i_p]["k"] == recs[i_r]["k"]
        assert not [x for x in recs[i_p:i_r] if x["key"] in ("tfr/plant/clock", "tfr/plant/truth")]
    print("\nconsole action latency [ms wall] (paced x4):", json.dumps(lat))
    th.join(120)
    assert not th.is_alive() and result, "the run did not finish"
    acts = [r for r in _timeline(out) if r["key"] == "tfr/console/action"]
    assert [a["status"] for a in acts[:4]] == ["forbidden", "forbidden", "bad-request", "bad-request"]
    assert {a["action"] for a in acts if a["status"] == "done"} == {"inject", "target", "failures", "safe", "mpc",
                                                                    "pause", "resume", "controller"}
    assert all("result" in a for a in acts)
    assert any(e.get("type") == "inject" and e.get("thruster") == 9 for e in result["events"])
    assert result["failed"] == [9]
