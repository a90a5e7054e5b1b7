"""The studio's frame change as the browser sees it: key press to the new image rendered.

    .venv/bin/python benchmarks/studio_latency.py [--presses 40]

Opens the studio on the shipped sample (480x360, its library, matched once so that the
skeleton, region, quadrangles and edge points are all drawn), connects Debian's chromium
through Playwright at 1600x1000, and presses L (next frame) repeatedly. Each latency runs
in the browser's own clock from the keydown event to the first animation frame after the
new frame's image arrived in the client's scene (plus one more frame, so it was drawn).
Two baselines in the same run: the server-side redraw alone (``Studio.redraw``), and this
browser's floor for any scene update - a 4x4 image node changed from the server, timed the
same way to its drawn frame - which is what a headless chromium rendering WebGL in
software (no GPU) costs per update, whatever the studio sends.
Target (the speed issue): 100 ms.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"
WAIT = """async () => {
  const tree = window.__viserSceneTree;
  const data = () => tree.getState()['/frame'].message.props._data;
  const before = data();
  const give_up = performance.now() + 5000;
  const t0 = await new Promise(resolve => { window.__kfKey = resolve;
                                            setTimeout(() => resolve(null), 5000); });
  if (t0 === null) return -1;  // no key press reached the page
  const ok = await new Promise(resolve => { const check = () => data() !== before
      ? resolve(true) : performance.now() > give_up ? resolve(false)
      : requestAnimationFrame(check); check(); });
  if (!ok) return -2;  // the key did not change the frame
  await new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)));
  return performance.now() - t0;
}"""
PROBE = """async () => {
  const tree = window.__viserSceneTree;
  const data = () => tree.getState()['/probe'].message.props._data;
  const before = data();
  const give_up = performance.now() + 5000;
  const ok = await new Promise(resolve => { const check = () => data() !== before
      ? resolve(true) : performance.now() > give_up ? resolve(false)
      : requestAnimationFrame(check); check(); });
  if (!ok) return -2;
  await new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)));
  return Date.now();
}"""
LISTEN = """() => window.addEventListener('keydown', () => window.__kfKey &&
  window.__kfKey(performance.now()), true)"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presses", type=int, default=40)
    args = parser.parse_args()
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise SystemExit("no chromium on this machine (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    from kfstudio.studio.serve import start

    with tempfile.TemporaryDirectory() as tmp:
        server, st = start([str(SAMPLE / "video.mp4")], library=str(SAMPLE / "library.kfl"),
                           project=Path(tmp) / "p", port=0, workers=2, level="transfer")
        try:
            st.run_matcher().join()
            probe = st.server.scene.add_image("/probe", np.zeros((4, 4, 3), np.uint8), 0.01,
                                              0.01, format="png", position=(0.0, 0.0, -1.0))
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=chromium,
                                            args=["--no-sandbox", "--disable-gpu"])
                page = browser.new_page(viewport={"width": 1600, "height": 1000})
                page.goto(st.url)
                page.wait_for_function(
                    "() => window.__viserSceneTree && window.__viserSceneTree.getState()"
                    "['/frame']", timeout=60_000)
                time.sleep(2.0)
                page.evaluate(LISTEN)
                page.mouse.click(800, 500, button="middle")  # focus the page, no tool action
                st.go(100)
                time.sleep(1.0)
                browser_ms = []
                for _ in range(args.presses):
                    # start waiting in the page (not awaited here), press, then collect
                    page.evaluate(f"() => {{ window.__kfWait = ({WAIT})(); }}")
                    time.sleep(0.05)
                    page.keyboard.press("l")
                    browser_ms.append(float(page.evaluate("() => window.__kfWait")))
                    time.sleep(0.2)
                floor_ms = []
                for i in range(args.presses):
                    page.evaluate(f"() => {{ window.__kfProbe = ({PROBE})(); }}")
                    time.sleep(0.05)
                    sent = 1000.0 * time.time()
                    probe.image = np.full((4, 4, 3), 40 + 5 * (i % 40), np.uint8)
                    drawn = float(page.evaluate("() => window.__kfProbe"))
                    if drawn > 0:
                        floor_ms.append(drawn - sent)
                    time.sleep(0.2)
                browser.close()
            server_ms = [1000 * st.redraw() for _ in range(20)]
        finally:
            st.close()
            server.stop()
    missed = {-1: "key press not seen", -2: "frame not changed"}
    for code, why in missed.items():
        if browser_ms.count(code):
            print(f"{browser_ms.count(code)} presses missed: {why}")
    b, s = np.array([m for m in browser_ms if m >= 0]), np.array(server_ms)
    if not len(b):
        raise SystemExit("no frame change was measured")
    print(f"key press -> new frame drawn in the browser, {len(b)} presses: median "
          f"{np.median(b):.0f} ms, 90th percentile {np.percentile(b, 90):.0f} ms, max "
          f"{b.max():.0f} ms")
    print(f"server-side redraw alone: median {np.median(s):.1f} ms; browser / server = "
          f"{np.median(b) / np.median(s):.1f}x")
    if floor_ms:
        f = np.array(floor_ms)
        print(f"this browser's floor, a 4x4 image changed from the server to drawn: median "
              f"{np.median(f):.0f} ms; frame change / floor = {np.median(b) / np.median(f):.2f}")


if __name__ == "__main__":
    main()
