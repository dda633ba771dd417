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
8. the ground truth (serve runs with the scene's gt.csv): the position in the loop, live
   MOTA and IDF1, the note that IDs start afresh when the scene loops, and the true people
   drawn on the floor map;
9. the layer toggles: the foreground mask on the camera views, and occupancy, trails and
   ground truth on the floor map, each on and off;
10. the selection mode: "all targets" at first; switching a target off turns it to "only
   the ticked targets", visibly; choosing "all targets" again selects every target on the
   link;
11. a camera view opens large on click and closes on Escape and on click; the labels in
   the camera views do not overlap;
12. training the background with people in view keeps every target tracked under its ID,
   with no more targets than true people (no ghosts), and Revert brings back the previous
   model (the same fingerprint);
a screenshot is saved.

Run by tests/gui_browser.rs; prints one JSON line with what it saw.
"""

import argparse
import json
import re
import socket
import sys
import time

from selenium import webdriver
from selenium.webdriver.chrome.options import Options
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
from selenium.webdriver.common.keys import Keys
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
    p.add_argument("--frames-per-loop", type=int, required=True,
                   help="the scene's length: serve runs it looping, with its ground truth")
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

        # 0. The cell starts stopped, and the banner says so; after a Reset it stays clear
        #    for a whole loop (the demo's robot stands clear of the scene's people).
        banner = driver.find_element(By.ID, "safety")
        assert "the cell starts stopped" in banner.text, banner.text
        seen["start_banner"] = banner.text
        token = driver.find_element(By.ID, "token")
        token.send_keys(args.token)
        driver.find_element(By.ID, "reset").click()
        wait.until(lambda d: d.find_element(By.ID, "safety").text.startswith("CLEAR"))
        # Each control that was taken says so.
        wait.until(lambda d: "stop is released" in d.find_element(By.ID, "message").text)
        seen["confirmed"] = {"reset": driver.find_element(By.ID, "message").text}
        # A stop the watchdog asserts (a frame set late on a loaded machine) is not the
        # robot's place: only a target within the radius fails the check.
        loop_s = args.frames_per_loop / 25.0
        until = time.time() + loop_s + 0.5
        late = []
        while time.time() < until:
            text = driver.find_element(By.ID, "safety").text
            if not text.startswith("CLEAR"):
                assert "no frame set for" in text and "target" not in text, \
                    f"the stop came back within a loop: {text}"
                late.append(text)
            time.sleep(0.1)
        seen["clear_for_s"] = round(loop_s + 0.5, 1)
        seen["watchdog_stops_in_clear_loop"] = len(late)
        token.clear()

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
        wait.until(lambda d: d.find_element(By.ID, "message").text.startswith("stopped"))
        seen["confirmed"]["stop"] = driver.find_element(By.ID, "message").text
        time.sleep(0.6)
        # A stopped tracker shows no frame rate, not its last one.
        assert driver.find_element(By.ID, "fps").text == "-", driver.find_element(By.ID, "fps").text
        seen["fps_when_stopped"] = "-"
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

        # 8. The ground truth and the live metrics.
        truth = driver.find_element(By.ID, "truth")
        assert truth.is_displayed(), "serve has the ground truth: the page must show it"
        position = driver.find_element(By.ID, "truth-position").text
        m = re.fullmatch(r"frame (\d+) / (\d+), loop (\d+)", position)
        assert m, f"position in the loop: {position!r}"
        page_truth = driver.execute_script("return state.view.truth")
        assert int(m.group(1)) == frame % args.frames_per_loop + 1, (position, frame)
        assert int(m.group(2)) == args.frames_per_loop, position
        assert int(m.group(3)) == frame // args.frames_per_loop + 1, (position, frame)
        mota = float(driver.find_element(By.ID, "mota").text)
        idf1 = float(driver.find_element(By.ID, "idf1").text)
        assert 0 < idf1 <= 1 and mota <= 1, (mota, idf1)
        assert "IDs" in truth.text and "loop" in truth.text, truth.text
        floor = driver.find_element(By.ID, "floor")
        people = len(page_truth["people"])
        assert people > 0 and int(floor.get_attribute("data-truth-drawn")) == people
        seen["truth"] = {"position": position, "mota": mota, "idf1": idf1, "people": people}

        # 9. The layer toggles, on the frame set the stopped tracker left.
        def toggle(name):
            driver.find_element(By.ID, f"layer-{name}").click()
            time.sleep(0.4)

        def floor_image():
            return driver.execute_script("return document.getElementById('floor').toDataURL()")

        def has_masks(value):
            return lambda d: all(c.get_attribute("data-has-mask") == value
                                 for c in d.find_elements(By.CSS_SELECTOR, "canvas.camera"))
        toggle("mask")
        wait.until(has_masks("1"))
        toggle("mask")
        wait.until(has_masks("0"))
        layers = {"mask": "on and off"}
        for name, attr in (("trails", "data-trails-drawn"), ("truth", "data-truth-drawn"),
                           ("occupancy", "data-occupancy-cells")):
            before_image, before = floor_image(), int(floor.get_attribute(attr))
            toggle(name)
            assert int(floor.get_attribute(attr)) == 0, f"{name} off: {attr}"
            if before > 0:
                assert floor_image() != before_image, f"{name} off changes nothing on the map"
            toggle(name)
            assert int(floor.get_attribute(attr)) == before, f"{name} on again: {attr}"
            assert floor_image() == before_image, f"{name} on again: not the same map"
            layers[name] = before
        seen["layers"] = layers

        # 11. A camera view opens large and closes again; labels do not overlap.
        first_camera = driver.find_element(By.CSS_SELECTOR, "canvas.camera")
        first_camera.click()
        zoom = driver.find_element(By.ID, "zoom")
        wait.until(lambda d: zoom.is_displayed())
        big = driver.find_element(By.ID, "zoom-canvas")
        assert big.size["width"] > first_camera.size["width"] * 1.5, (big.size, first_camera.size)
        driver.find_element(By.TAG_NAME, "body").send_keys(Keys.ESCAPE)
        wait.until(lambda d: not zoom.is_displayed())
        first_camera.click()
        wait.until(lambda d: zoom.is_displayed())
        zoom.click()
        wait.until(lambda d: not zoom.is_displayed())
        for c in driver.find_elements(By.CSS_SELECTOR, "canvas.camera"):
            rects = json.loads(c.get_attribute("data-labels") or "[]")
            for i, a in enumerate(rects):
                for b in rects[i + 1:]:
                    apart = (a["x"] + a["w"] <= b["x"] or b["x"] + b["w"] <= a["x"] or
                             a["y"] + a["h"] <= b["y"] or b["y"] + b["h"] <= a["y"])
                    assert apart, f"camera {c.get_attribute('data-camera')}: labels {a} and {b} overlap"
        seen["zoom"] = "opens on click, closes on Escape and on click"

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

        # 10. The selection mode, before and after a switch.
        def mode():
            label = driver.find_element(By.ID, "selection-label")
            checked = [r.get_attribute("value")
                       for r in driver.find_elements(By.CSS_SELECTOR, "input[name=selection-mode]")
                       if r.is_selected()]
            return checked, label.get_attribute("data-mode"), label.text
        assert mode()[:2] == (["all"], "all"), mode()
        modes = [mode()[2]]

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
        wait.until(lambda d: mode()[:2] == (["these"], "these"))
        assert "NOT selected" in mode()[2], mode()
        modes.append(mode()[2])
        # Back to all targets: the link selects every one again.
        driver.find_element(By.ID, "mode-all").click()
        deadline = time.time() + 10
        while True:
            reply = link_request(args.link, {"request": "targets"})
            if all(t["selected"] for t in reply["targets"]):
                break
            assert time.time() < deadline, f"'all targets' not on the link: {reply['targets']}"
            time.sleep(0.1)
        wait.until(lambda d: mode()[:2] == (["all"], "all"))
        seen["selection_modes"] = modes

        # 5. Start again: frame sets flow; the screenshot shows the running system.
        driver.find_element(By.ID, "start").click()
        wait.until(lambda d: d.find_element(By.ID, "message").text.startswith("started"))
        seen["confirmed"]["start"] = driver.find_element(By.ID, "message").text
        wait.until(lambda d: int(d.find_element(By.TAG_NAME, "body").get_attribute("data-frame")) > frame + 5)
        assert driver.find_element(By.ID, "fps").text != "-"
        # 6. Train the background from the next 5 frame sets: progress, then done.
        # 12. ... with people in view, once this pass's people are tracked (the start of a
        # pass has the last pass's targets still coasting), ending well within the pass.
        def page_state():
            return driver.execute_script(
                "return [state.view.frame, state.view.truth, state.view.targets.map((t) => t.id)]")
        settled = args.frames_per_loop // 5
        wait.until(lambda d: settled <= page_state()[1]["frame_in_loop"] <= settled + 15)
        start_frame, truth_before, ids_before = page_state()
        pass_before = truth_before["pass"]
        assert ids_before and len(ids_before) == len(truth_before["people"]), (ids_before, truth_before)
        background = driver.find_element(By.ID, "background-state")
        initial_fingerprint = background.get_attribute("data-fingerprint")
        assert background.get_attribute("data-source") == "initial"
        assert not driver.find_element(By.ID, "revert").is_enabled(), "nothing to revert yet"
        frames = driver.find_element(By.ID, "train-frames")
        frames.clear()
        frames.send_keys("5")
        # The control row keeps its layout while the training's words change (measured
        # within the row: the banner above may grow with a watchdog stop meanwhile).
        def reset_in_row():
            # Both boxes in one script, so that nothing moves between the two readings.
            return driver.execute_script(
                "const r = document.getElementById('controls').getBoundingClientRect();"
                "const b = document.getElementById('reset').getBoundingClientRect();"
                "return [b.left - r.left, b.top - r.top, r.height];")
        reset_at = reset_in_row()
        driver.find_element(By.ID, "train").click()
        wait.until(lambda d: "training a new background from the next 5" in d.find_element(By.ID, "message").text)
        seen["confirmed"]["train"] = driver.find_element(By.ID, "message").text
        moved = set()
        while not driver.find_element(By.ID, "train-state").text.startswith("trained from 5"):
            moved.add((driver.find_element(By.ID, "train-state").text.split(" ")[0],
                       reset_in_row() != reset_at))
            time.sleep(0.02)
        moved.add(("trained", reset_in_row() != reset_at))
        assert not any(m for _, m in moved), f"the control row reflowed: {sorted(moved)}"
        seen["training"] = driver.find_element(By.ID, "train-state").text
        seen["row_kept_through"] = sorted(w for w, _ in moved)
        wait.until(lambda d: background.get_attribute("data-source") == "trained")
        trained_fingerprint = background.get_attribute("data-fingerprint")
        assert trained_fingerprint != initial_fingerprint
        done_frame = page_state()[0]
        wait.until(lambda d: page_state()[0] >= done_frame + 10)
        frame_after, truth_after, ids_after = page_state()
        assert truth_after["pass"] == pass_before, \
            f"the scene looped during the check (frame sets {start_frame} to {frame_after})"
        assert set(ids_before) <= set(ids_after), \
            f"targets before training {ids_before}, after {ids_after}"
        assert len(ids_after) <= len(truth_after["people"]), \
            f"ghosts: {ids_after} tracked, {len(truth_after['people'])} people there"
        seen["kept_ids"] = {"before": ids_before, "after": ids_after,
                            "frames": [start_frame, frame_after],
                            "background": background.text}
        # Revert: the previous model is back.
        revert = driver.find_element(By.ID, "revert")
        assert revert.is_enabled()
        revert.click()
        wait.until(lambda d: "reverting" in d.find_element(By.ID, "message").text)
        seen["confirmed"]["revert"] = driver.find_element(By.ID, "message").text
        wait.until(lambda d: background.get_attribute("data-source") == "reverted")
        assert background.get_attribute("data-fingerprint") == initial_fingerprint
        assert "previous model restored" in background.text, background.text
        wait.until(lambda d: not revert.is_enabled())
        seen["reverted"] = background.text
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
