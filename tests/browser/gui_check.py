#!/usr/bin/env python3
"""Drives cuetrack's GUI in headless Chromium (Selenium + Debian's chromedriver) against a
running `cuetrack serve`, and checks it with the robot link:

1. every camera view renders an image (a drawn canvas, not a blank one);
2. with the tracker stopped from the GUI, the number of targets the page shows equals the
   number the tracker reports on the robot link, for the same frame set;
3. switching a target off in the page makes the link report it unselected;
4. a control with a wrong token is refused and changes nothing;
5. Start resumes the tracker;
6. Train retrains the background from the next 5 frame sets and the page says so;
7. the cue-ratings table shows, per camera, the class of every cue that the link reports
   for the same frame set, and strikes out exactly the cues whose weight is 0;
a screenshot is saved.

Run by tests/gui_browser.rs; prints one JSON line with what it saw.
"""

import argparse
import json
import socket
import sys
import time

from selenium import webdriver
from selenium.webdriver.chrome.options import Options
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
from selenium.webdriver.support.ui import WebDriverWait

TIMEOUT_S = 60


def link_request(addr, request):
    """One request on the robot link; pushed safety events are skipped."""
    host, port = addr.rsplit(":", 1)
    with socket.create_connection((host, int(port)), timeout=10) as sock:
        sock.sendall((json.dumps(request) + "\n").encode())
        reader = sock.makefile("r")
        while True:
            line = reader.readline()
            if not line:
                raise RuntimeError("robot link closed")
            reply = json.loads(line)
            if reply.get("reply") != "safety_event":
                return reply


def canvas_spread(driver, canvas):
    """Standard deviation of the canvas's grey levels: 0 for a blank canvas."""
    return driver.execute_script(
        """
        const c = arguments[0];
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let n = 0, s = 0, s2 = 0;
        for (let i = 0; i < d.length; i += 4 * 7) {
          const g = (d[i] + d[i + 1] + d[i + 2]) / 3;
          n++; s += g; s2 += g * g;
        }
        return Math.sqrt(Math.max(0, s2 / n - (s / n) ** 2));
        """,
        canvas,
    )


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--gui", required=True, help="http://host:port/")
    p.add_argument("--link", required=True, help="host:port")
    p.add_argument("--token", required=True)
    p.add_argument("--screenshot", required=True)
    p.add_argument("--chromium", default="/usr/bin/chromium")
    p.add_argument("--driver", default="/usr/bin/chromedriver")
    args = p.parse_args()

    options = Options()
    options.binary_location = args.chromium
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--window-size=1400,1250"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(args.driver), options=options)
    seen = {}
    try:
        driver.get(args.gui)
        wait = WebDriverWait(driver, TIMEOUT_S)
        first = link_request(args.link, {"request": "targets"})
        cameras = first["cameras_live"] + len(first["cameras_lost"])

        # 1. Every camera view has drawn an image.
        def drawn(d):
            canvases = d.find_elements(By.CSS_SELECTOR, "canvas.camera")
            return len(canvases) == cameras and all(
                c.get_attribute("data-has-image") == "1" for c in canvases)
        wait.until(drawn)
        spreads = [canvas_spread(driver, c)
                   for c in driver.find_elements(By.CSS_SELECTOR, "canvas.camera")]
        assert all(s > 5 for s in spreads), f"blank camera views: grey spread {spreads}"
        seen["camera_views"] = len(spreads)
        seen["camera_grey_spread"] = [round(s, 1) for s in spreads]

        wait.until(lambda d: int(d.find_element(By.ID, "target-count").text) > 0)

        # 4. A wrong token is refused and changes nothing.
        token = driver.find_element(By.ID, "token")
        token.send_keys("not-the-token")
        driver.find_element(By.ID, "stop").click()
        wait.until(lambda d: "wrong control token" in d.find_element(By.ID, "message").text)
        time.sleep(0.3)
        assert driver.find_element(By.ID, "run-state").text == "running"
        seen["wrong_token"] = driver.find_element(By.ID, "message").text

        # 2. Stop from the page; once no frame set comes, page and link show the same one.
        token.clear()
        token.send_keys(args.token)
        driver.find_element(By.ID, "stop").click()
        wait.until(lambda d: d.find_element(By.ID, "run-state").text == "stopped")
        time.sleep(0.6)
        body = driver.find_element(By.TAG_NAME, "body")
        frame = int(body.get_attribute("data-frame"))
        rows = driver.find_elements(By.CSS_SELECTOR, "#targets tr.target")
        shown = sorted(int(r.get_attribute("data-id")) for r in rows)
        reply = link_request(args.link, {"request": "targets"})
        tracked = sorted(t["id"] for t in reply["targets"])
        assert reply["frame"] == frame, f"page shows frame set {frame}, link {reply['frame']}"
        assert int(driver.find_element(By.ID, "target-count").text) == len(tracked)
        assert shown == tracked, f"page shows targets {shown}, tracker reports {tracked}"
        assert reply["safety"]["stop"], "stopped tracker: the watchdog must stop the robot"
        assert "STOP" in driver.find_element(By.ID, "safety").text
        seen["frame"] = frame
        seen["targets_shown"] = shown
        seen["targets_tracked"] = tracked

        # 7. The cue ratings (adaptive fusion is the default): page and link agree.
        # One snapshot in the page: the poll rewrites the table a few times a second.
        heads, rows = driver.execute_script(
            """
            const t = document.getElementById('cue-ratings');
            const heads = [...t.tHead.querySelectorAll('th')].map((h) => h.textContent);
            const rows = [...t.tBodies[0].rows].map((r) => [...r.cells].map(
              (c) => [c.textContent, c.classList.contains('dropped')]));
            return [heads, rows];
            """
        )
        rated = {
            row[0][0]: {name: (text, dropped) for name, (text, dropped) in zip(heads[1:], row[1:])}
            for row in rows
        }
        linked = {
            camera: {name: (r["class"], r["weight"] == 0) for name, r in cues.items()}
            for camera, cues in reply["cues"].items()
        }
        assert linked, "adaptive fusion is the default: the link must report cue ratings"
        assert rated == linked, f"page rates the cues {rated}, link {linked}"
        seen["cue_ratings"] = rated

        # 3. Switch the first target off; the link reports it unselected.
        off = shown[0]
        driver.find_element(By.CSS_SELECTOR, f"input.select[data-id='{off}']").click()
        deadline = time.time() + 10
        while True:
            reply = link_request(args.link, {"request": "targets"})
            states = {t["id"]: t["selected"] for t in reply["targets"]}
            if states.get(off) is False:
                break
            assert time.time() < deadline, f"link still reports {off} selected: {states}"
            time.sleep(0.1)
        assert all(states[i] for i in states if i != off), states
        seen["deselected"] = off
        seen["link_selected"] = states

        # 5. Start again: frame sets flow; the screenshot shows the running system.
        driver.find_element(By.ID, "start").click()
        wait.until(lambda d: int(d.find_element(By.TAG_NAME, "body").get_attribute("data-frame")) > frame + 5)
        # 6. Train the background from the next 5 frame sets: progress, then done.
        frames = driver.find_element(By.ID, "train-frames")
        frames.clear()
        frames.send_keys("5")
        driver.find_element(By.ID, "train").click()
        wait.until(lambda d: d.find_element(By.ID, "train-state").text.startswith("trained from 5"))
        seen["training"] = driver.find_element(By.ID, "train-state").text
        driver.find_element(By.ID, "reset").click()
        time.sleep(1.0)
        driver.save_screenshot(args.screenshot)
        seen["screenshot"] = args.screenshot
        seen["browser"] = driver.capabilities.get("browserVersion")
    finally:
        driver.quit()
    print(json.dumps(seen))


if __name__ == "__main__":
    try:
        main()
    except AssertionError as e:
        print(f"GUI check failed: {e}", file=sys.stderr)
        sys.exit(1)
