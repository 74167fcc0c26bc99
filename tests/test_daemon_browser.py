"""The dashboard in a real browser (Debian's headless chromium driven by selenium through
chromium-driver) against `pentabot daemon --camera sim` on the firmware emulator: the page
loads and shows the camera, a click on the image moves the target and the ball follows, and
the emergency-stop button turns the coils off, as the emulated board applies them.

The screenshot goes to the test's folder; set PENTABOT_DASHBOARD_PNG=docs/dashboard.png to
refresh the README's.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from pentabot.daemon.client import spawned_daemon

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
DRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"

pytestmark = pytest.mark.skipif(not (Path(CHROMIUM).exists() and Path(DRIVER).exists()),
                                reason="needs Debian's chromium and chromium-driver (scripts/install-system-deps.sh)")


def _wait(fn, timeout_s: float, what: str, poll_s: float = 0.05):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = fn()
        if got:
            return got
        time.sleep(poll_s)
    raise AssertionError(f"no {what} within {timeout_s} s")


@pytest.fixture()
def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1200,1060", "--hide-scrollbars"):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(executable_path=DRIVER), options=opts)
    try:
        yield driver
    finally:
        driver.quit()


def test_dashboard_click_moves_the_ball_and_estop_turns_the_coils_off(tmp_path, browser):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    with spawned_daemon(tmp_path) as (client, emu, _):
        browser.get(client.base_url + "/")
        js = browser.execute_script
        _wait(lambda: js("return window.dashboard && window.dashboard.frames > 2 && window.dashboard.status"), 20,
              "camera frames and status in the page")
        assert "Pentabot" in browser.title
        assert browser.find_element(By.ID, "estop").is_displayed()

        browser.find_element(By.ID, "control-btn").click()
        _wait(lambda: js("return window.dashboard.control"), 10, "control taken by the page")
        browser.find_element(By.ID, "start").click()
        _wait(lambda: client.status()["state"] == "running", 20, "a run started from the page")
        assert "running" in _wait(lambda: browser.find_element(By.ID, "state").text == "running" and "running",
                                  10, "the state badge")

        # a target 12 mm right of and 8 mm above the centre, clicked where the camera shows it
        cal_target = np.array([0.012, -0.067])
        canvas = browser.find_element(By.ID, "camera")
        size = canvas.size
        from pentabot.daemon.sim_rig import SimRig  # the same calibration the daemon made (same seed)
        from pentabot.model.scenario import load_scenario

        u, v = SimRig(load_scenario("2d"), (640, 480)).calibration.world_to_pixel(cal_target[None])[0]
        px0 = js("return window.dashboard.live.pos_px")
        ActionChains(browser).move_to_element_with_offset(
            canvas, int(round(u - size["width"] / 2)), int(round(v - size["height"] / 2))).click().perform()

        def target_moved():
            t = client.get("/api/live")["target_m"]
            return t is not None and np.linalg.norm(np.array(t) - cal_target) < 0.001

        _wait(target_moved, 10, "the target where the page was clicked")

        seen = []

        def ball_there():
            live = js("return window.dashboard.live")
            seen.append((live["pos_px"], live["target_px"]))
            return live["pos_px"] and np.hypot(live["pos_px"][0] - u, live["pos_px"][1] - v) < 12  # ~2 mm

        try:
            _wait(ball_there, 30, "the ball (as the page shows it) at the clicked target")
        except AssertionError:
            raise AssertionError(f"ball/target px seen: {seen[::20]}; clicked {u:.1f}, {v:.1f}") from None
        px1 = js("return window.dashboard.live.pos_px")
        assert np.hypot(px1[0] - px0[0], px1[1] - px0[1]) > 20, "the ball moved on the page"
        time.sleep(1.5)  # let the plots fill
        shot = tmp_path / "dashboard.png"
        browser.save_screenshot(str(shot))
        if os.environ.get("PENTABOT_DASHBOARD_PNG"):
            shutil.copy(shot, os.environ["PENTABOT_DASHBOARD_PNG"])
        assert np.any(emu.applied_duties()[1]), "the run drives the coils"

        epoch = emu.epoch_monotonic_s()
        t_click = time.monotonic()
        browser.find_element(By.ID, "estop").click()
        _wait(lambda: not np.any(emu.applied_duties()[1]), 2, "coils off after the e-stop click")
        t_emu, duties = emu.duty_history()
        off = [t + epoch for t, d in zip(t_emu, duties, strict=True) if t + epoch >= t_click and not np.any(d)]
        assert off, "the duty log shows the coils switched off after the click"
        latency_ms = (off[0] - t_click) * 1e3
        print(f"e-stop click -> coils off (emulator duty log): {latency_ms:.1f} ms")
        assert latency_ms < 1000
        st = _wait(lambda: (s := client.status())["state"] == "fault" and s, 5, "the latched fault")
        assert "emergency_stop" in st["board"]["faults"] and st["run"]["reason"] == "emergency_stop"
        _wait(lambda: "emergency_stop" in browser.find_element(By.ID, "faults").text, 5, "the fault on the page")
        time.sleep(1.0)
        assert not np.any(emu.applied_duties()[1]), "and they stay off"
