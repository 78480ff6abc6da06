#!/usr/bin/env python3
"""The operator's page in a real browser: headless Chromium (Debian's chromium and
chromium-driver) driven by Selenium loads the daemon's page, sees the live image update,
clicks the part, and waits until the daemon enrolled and tracks it; the overlay is found in
the image; a client outside [modbus] write_allow is refused; /metrics is parsed by
prometheus_client's parser. Prints one JSON line of step timings; exits non-zero with the
reason on the first failure.

Usage: web_page.py --url http://127.0.0.1:PORT --click X,Y [--screenshot FILE] [--timeout S]
"""

import argparse
import http.client
import json
import sys
import time
import urllib.parse
import urllib.request

from prometheus_client.parser import text_string_to_metric_families
from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By


def fail(msg):
    print(f"web_page.py: {msg}", file=sys.stderr)
    sys.exit(1)


def wait(what, timeout, f, every=0.05):
    t0 = time.monotonic()
    while True:
        v = f()
        if v:
            return v
        if time.monotonic() - t0 > timeout:
            fail(f"timed out ({timeout} s) waiting for {what}")
        time.sleep(every)


def browser():
    opts = webdriver.ChromeOptions()
    opts.binary_location = "/usr/bin/chromium"
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--window-size=1280,960"):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=opts)


# Counts the overlay's green (the estimate's outline, tint and axis) in the live image.
COUNT_OVERLAY = """
const img = document.getElementById('live');
if (!img.complete || img.naturalWidth === 0) return -1;
const c = document.createElement('canvas');
c.width = img.naturalWidth; c.height = img.naturalHeight;
const g = c.getContext('2d'); g.drawImage(img, 0, 0);
const d = g.getImageData(0, 0, c.width, c.height).data;
let n = 0;
for (let i = 0; i < d.length; i += 4) {
  if (d[i + 1] > 180 && d[i] < 110 && d[i + 2] < 120) n++;
}
return n;
"""


def request_from(method, url, path, source_ip):
    """`method path` from the address `source_ip`: (status, body)."""
    u = urllib.parse.urlparse(url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=10, source_address=(source_ip, 0))
    conn.request(method, path)
    r = conn.getresponse()
    body = r.read().decode()
    conn.close()
    return r.status, body


def check_metrics(url):
    text = urllib.request.urlopen(url + "/metrics", timeout=10).read().decode()
    families = {f.name: f for f in text_string_to_metric_families(text)}
    for name in ("superpose_frames_processed", "superpose_frames_dropped",
                 "superpose_poses_published", "superpose_losses", "superpose_reacquisitions",
                 "superpose_stage_latency_seconds", "superpose_camera_faults",
                 "superpose_modbus_clients", "superpose_modbus_requests", "superpose_state"):
        if name not in families:
            fail(f"/metrics has no {name}: {sorted(families)}")
    value = lambda fam, sample: next(s.value for s in families[fam].samples if s.name == sample)
    frames = value("superpose_frames_processed", "superpose_frames_processed_total")
    poses = value("superpose_poses_published", "superpose_poses_published_total")
    if not (frames > 0 and 0 < poses <= frames):
        fail(f"/metrics: {frames} frames, {poses} poses")
    tracking = [s for s in families["superpose_state"].samples if s.labels["state"] == "tracking"]
    if [s.value for s in tracking] != [1.0]:
        fail(f"/metrics: superpose_state tracking is {tracking}")
    # Each stage's histogram: cumulative buckets, +Inf equal to the count.
    by_stage = {}
    for s in families["superpose_stage_latency_seconds"].samples:
        by_stage.setdefault(s.labels["stage"], []).append(s)
    for stage, samples in by_stage.items():
        buckets = [s.value for s in samples if s.name.endswith("_bucket")]
        count = next(s.value for s in samples if s.name.endswith("_count"))
        if buckets != sorted(buckets) or buckets[-1] != count:
            fail(f"/metrics: stage {stage}: buckets {buckets}, count {count}")
    if by_stage["total"][-1].value < frames - 1:
        fail("/metrics: total latency counted fewer frames than were processed")
    return {"families": len(families), "frames": frames, "poses": poses}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--click", required=True)
    ap.add_argument("--screenshot")
    ap.add_argument("--timeout", type=float, default=120.0)
    a = ap.parse_args()
    cx, cy = (int(v) for v in a.click.split(","))
    timings = {}
    t0 = time.monotonic()
    d = browser()
    try:
        timings["browser_start_s"] = time.monotonic() - t0
        t = time.monotonic()
        d.get(a.url + "/")
        frames = lambda: int(d.find_element(By.TAG_NAME, "body").get_attribute("data-frames") or 0)
        state = lambda: d.find_element(By.TAG_NAME, "body").get_attribute("data-state")
        wait("the live image to update 3 times", a.timeout, lambda: frames() >= 3)
        timings["first_3_images_s"] = time.monotonic() - t
        if state() != "waiting_for_enrollment":
            fail(f"before the click the state is {state()}, not waiting_for_enrollment")
        # The click, at the part's pixel of the image as shown (the page scales it).
        img = d.find_element(By.ID, "live")
        nat_w = d.execute_script("return arguments[0].naturalWidth", img)
        rect = img.rect
        scale = rect["width"] / nat_w
        off_x = cx * scale - rect["width"] / 2
        off_y = cy * scale - rect["height"] / 2
        t = time.monotonic()
        ActionChains(d).move_to_element_with_offset(img, off_x, off_y).click().perform()
        command = lambda: d.find_element(By.TAG_NAME, "body").get_attribute("data-command")
        done = wait("the enroll command to end", a.timeout,
                    lambda: command() if command() and not command().endswith("pending") else None)
        if done != "1:ok":
            fail(f"the click's enroll command ended {done}")
        timings["click_to_enrolled_s"] = time.monotonic() - t
        wait("tracking after the click", a.timeout, lambda: state() == "tracking")
        timings["click_to_tracking_s"] = time.monotonic() - t
        # A picture taken after tracking began shows the overlay.
        seen = frames()
        wait("two more images", a.timeout, lambda: frames() >= seen + 2)
        overlay = wait("the overlay in the live image", a.timeout,
                       lambda: (lambda n: n if n > 200 else None)(d.execute_script(COUNT_OVERLAY)))
        ref_ok = wait("the reference image", a.timeout, lambda: d.execute_script(
            "const r = document.getElementById('reference'); return r.complete && r.naturalWidth > 0"))
        if a.screenshot:
            d.save_screenshot(a.screenshot)
        timings["overlay_pixels"] = overlay
        timings["reference_shown"] = bool(ref_ok)
    finally:
        d.quit()
    # Outside the write allow-list (127.0.0.2 is loopback too): read-only.
    code, body = request_from("POST", a.url, "/api/forget", "127.0.0.2")
    if code != 403:
        fail(f"POST /api/forget from 127.0.0.2 answered {code} {body!r}, not 403")
    code, body = request_from("GET", a.url, "/api/status", "127.0.0.2")
    status = json.loads(body)
    if code != 200 or status["may_write"] is not False or status["state"] != "tracking":
        fail(f"GET /api/status from 127.0.0.2: {code} {body[:200]}")
    timings["refused_from_127_0_0_2"] = True
    timings["metrics"] = check_metrics(a.url)
    health = urllib.request.urlopen(a.url + "/healthz", timeout=10)
    if health.status != 200:
        fail(f"/healthz answered {health.status}")
    print(json.dumps(timings))


if __name__ == "__main__":
    main()
