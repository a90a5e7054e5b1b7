"""The README's screenshots of the studio: the sample, matched, in Debian's chromium.

    .venv/bin/python docs/make_screenshots.py [--out docs/images] [--frames 750]

Starts the studio on the shipped sample (trimmed to --frames) with its library and a
temporary project, runs the matcher, and saves docs/images/studio-*.png at 1600x1000:
a tracked frame with the timeline, the correspondence field of one joint, and a key frame
being edited.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "forehand"


def wait(fn, timeout=600.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if fn():
            return
        time.sleep(0.2)
    raise TimeoutError("the studio did not get there in time")


def main() -> None:
    from playwright.sync_api import sync_playwright

    from kfstudio.evaluation.cases import trimmed
    from kfstudio.studio.serve import start

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    parser.add_argument("--frames", type=int, default=750)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise SystemExit("make_screenshots: no chromium (apt-get install chromium)")
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        video, _ = trimmed(SAMPLE, Path(tmp) / "clip", args.frames)
        server, st = start([str(video)], library=str(SAMPLE / "library.kfl"),
                           project=str(Path(tmp) / "project"), port=0, workers=args.workers)
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=chromium,
                                            args=["--no-sandbox", "--disable-gpu"])
                page = browser.new_page(viewport={"width": 1600, "height": 1000})
                page.goto(st.url)  # with the run's token
                page.wait_for_function("() => window.__viserMutable && "
                                       "window.__viserMutable.nodeRefFromName['/frame']",
                                       timeout=60_000)
                time.sleep(1.0)
                for note in page.locator(".mantine-Notification-root").all():
                    note.locator("button").first.click()
                st.run_matcher()
                wait(lambda: st.result is not None and not st.job.is_alive())
                for note in page.locator(".mantine-Notification-root").all():
                    note.locator("button").first.click()
                frame = min(98, args.frames - 1)

                def snap(name: str) -> None:
                    time.sleep(1.5)
                    page.screenshot(path=str(args.out / f"studio-{name}.png"))
                    print("wrote", args.out / f"studio-{name}.png")

                st.go(frame)
                snap("tracked")
                st.gui.joint.value = "r_wrist"
                st.gui.show_field.value = True
                st.gui.show_edges.value = False
                st.redraw()
                snap("field")
                st.gui.show_field.value = False
                st.gui.show_edges.value = True
                key = st.session.keyframe_specs()[0]
                st.go(key["frame"])
                page.get_by_role("tab", name="Key frames").click()
                snap("keyframe")
                browser.close()
        finally:
            st.close()
            server.stop()


if __name__ == "__main__":
    main()
