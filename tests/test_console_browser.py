"""The web console end to end in a real headless Chromium (Debian's /usr/bin/chromium driven by
Playwright): a paced HIL run with its console, the page updating, an operator injecting a
failure of thruster 9 by clicking, and the plant's event and the MPC's new mask on the page.

Playwright's own browser download is not used (not reachable here); scripts/setup.sh installs
Debian's chromium, and the test fails (never skips) when it is missing."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from playwright.sync_api import expect, sync_playwright

from testbed.hil import scenario as scn
from testbed.hil.orchestrator import run_hil

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]


def _wait_json(path: Path, timeout: float) -> dict:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if path.exists():
            try:
                return json.loads(path.read_text())
            except ValueError:
                pass
        time.sleep(0.05)
    raise AssertionError(f"{path} did not appear within {timeout:g} s")


@pytest.fixture(scope="module")
def paced_run(tmp_path_factory):
    """A paced (x4) run of the default maneuver with no failure at start, console on; joined at the end."""
    out = tmp_path_factory.mktemp("console-browser") / "run"
    sc = scn.with_overrides(scn.load(None), duration_s=80.0, failed=(), clock_mode="paced", factor=4.0,
                            announce_failures=True)  # the plant announces the console's injection
    result: dict = {}
    th = threading.Thread(target=lambda: result.update(run_hil(sc, out, console=True)), daemon=True)
    th.start()
    info = _wait_json(out / "console.ready", 90)
    yield out, info, result, th
    th.join(150)
    assert not th.is_alive(), "the run did not finish"


def _browser(p):
    assert Path(CHROMIUM).exists(), "Debian's chromium is missing: run scripts/setup.sh"
    return p.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)


def test_console_in_chromium_shows_an_injected_failure_and_the_mpc_mask(paced_run, tmp_path):
    out, info, result, th = paced_run
    token = Path(info["token_file"]).read_text().strip()
    shot = tmp_path / "console.png"
    with sync_playwright() as p:
        browser = _browser(p)
        try:
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.goto(info["url"] + "#token=" + token)
            # the state updates: sim time advances, the ground's telemetry shows MPC mode
            expect(page.locator("#conn")).to_have_text("live", timeout=20_000)
            expect(page.locator("#banner")).to_have_attribute("data-mode", "MPC", timeout=30_000)
            t1 = float(page.locator("#simtime").text_content())
            page.wait_for_function(f"Number(document.getElementById('simtime').textContent) > {t1 + 2}",
                                   timeout=20_000)
            expect(page.locator("#solver-mask")).to_have_text("none")
            # the token came from the URL fragment and is gone from the address bar
            assert "token" not in page.url
            # a wrong token is refused (403) and the refusal is listed
            page.fill("#token", "not-the-token")
            page.click("#act-pause")
            expect(page.locator("#actions")).to_contain_text("pause: forbidden", timeout=10_000)
            page.fill("#token", token)
            # inject failure: thruster 9
            page.select_option("#inject-thruster", "9")
            page.click("#act-inject")
            expect(page.locator("#actions")).to_contain_text("inject: done", timeout=10_000)
            expect(page.locator("#events")).to_contain_text("plant: thruster 9 failed (stuck-off)", timeout=10_000)
            expect(page.locator("#solver-mask")).to_have_text("[9]", timeout=20_000)
            # plots and panels drawn from the feed
            assert page.locator("#plot-pos .uplot").count() == 1
            assert page.locator("#plot-att .uplot").count() == 1
            expect(page.locator("#verdict-counts")).to_contain_text("ACCEPTED")
            expect(page.locator("#health")).to_contain_text("tfr/gs/health", timeout=20_000)
            page.wait_for_timeout(4000)  # a few more periods of flight after the failure
            page.screenshot(path=str(shot), full_page=True)
        finally:
            browser.close()
    print(f"\nconsole screenshot: {shot}")
    assert shot.stat().st_size > 20_000
    th.join(150)  # the run ends inside this test (its processes are checked when the test ends)
    assert result.get("failed") == [9], "the plant's summary does not list the injected failure"


def test_replay_of_the_finished_run_with_the_scrub_bar(paced_run, tmp_path):
    """`tfr-hil console --replay OUT`: the recorded run, its operator actions, and a scrub bar that
    moves the whole page to an earlier time (before the injected failure: no failure event, mask none)."""
    out, _, result, th = paced_run
    th.join(150)
    assert result, "the run did not finish"
    ready = tmp_path / "replay.ready"
    proc = subprocess.Popen([sys.executable, "-m", "testbed.console.cli", "--replay", str(out),
                             "--ready-file", str(ready)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        info = _wait_json(ready, 60)
        inject_t = next(e["t"] for e in result["events"] if e.get("type") == "inject")
        with sync_playwright() as p:
            browser = _browser(p)
            try:
                page = browser.new_page(viewport={"width": 1600, "height": 1000})
                page.goto(info["url"])
                expect(page.locator("#replaybar")).to_be_visible(timeout=20_000)
                expect(page.locator("#conn")).to_have_text("replay", timeout=20_000)
                # at the end of the run: the failure, the mask, and the operator's actions as recorded
                expect(page.locator("#simtime")).to_have_text("80", timeout=20_000)
                expect(page.locator("#events")).to_contain_text("plant: thruster 9 failed")
                expect(page.locator("#solver-mask")).to_have_text("[9]")
                expect(page.locator("#actions")).to_contain_text("inject: done")
                expect(page.locator("#actions")).to_contain_text("pause: forbidden")
                assert page.locator("#act-inject").is_disabled()
                # scrub to before the failure
                before = int(inject_t) - 3
                page.locator("#scrub").fill(str(before))
                expect(page.locator("#simtime")).to_have_text(str(before), timeout=10_000)
                expect(page.locator("#events")).not_to_contain_text("thruster 9 failed")
                expect(page.locator("#solver-mask")).to_have_text("none")
                # play runs the cursor forward
                page.click("#play")
                page.wait_for_function(f"Number(document.getElementById('simtime').textContent) > {before + 2}",
                                       timeout=10_000)
                page.screenshot(path=str(tmp_path / "replay.png"), full_page=True)
            finally:
                browser.close()
        print(f"\nreplay screenshot: {tmp_path / 'replay.png'}")
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
