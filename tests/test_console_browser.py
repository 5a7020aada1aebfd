"""The web console end to end in a real headless Chromium (Debian's /usr/bin/chromium driven by
Playwright): a paced HIL run with its console, the page updating, an operator injecting a
failure of thruster 9 by clicking, and the plant's event and the MPC's new mask on the page.

Playwright's own browser download is not used (not reachable here); scripts/setup.sh installs
Debian's chromium, and the test fails (never skips) when it is missing."""

from __future__ import annotations

import json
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


@pytest.fixture
def paced_run(tmp_path):
    """A paced (x4) run of the default maneuver with no failure at start, console on; joined at the end."""
    out = tmp_path / "run"
    sc = scn.with_overrides(scn.load(None), duration_s=80.0, failed=(), clock_mode="paced", factor=4.0)
    result: dict = {}
    th = threading.Thread(target=lambda: result.update(run_hil(sc, out, console=True)), daemon=True)
    th.start()
    info = _wait_json(out / "console.ready", 90)
    yield out, info, result
    th.join(150)
    assert not th.is_alive(), "the run did not finish"


def test_console_in_chromium_shows_an_injected_failure_and_the_mpc_mask(paced_run, tmp_path):
    out, info, result = paced_run
    assert Path(CHROMIUM).exists(), "Debian's chromium is missing: run scripts/setup.sh"
    token = Path(info["token_file"]).read_text().strip()
    shot = tmp_path / "console.png"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)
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
