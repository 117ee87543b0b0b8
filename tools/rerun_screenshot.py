"""Screenshot a stored episode's Rerun recording in Rerun's web viewer, in headless Chromium, on a machine with no
screen and no GPU.

    python tools/rerun_screenshot.py DATASET_DIR --episode K --out docs/images/rerun-episode.png

docs/images/rerun-episode.png is episode 19 of the test suite's tiny dataset:

    bila-sim generate --out data/tiny --episodes 24 --seed 0
    python tools/rerun_screenshot.py data/tiny --episode 19 --out docs/images/rerun-episode.png

The recording is written as `bila_sim.report.rerun.episode_recording` writes it (into a temporary folder, or
``--rrd FILE`` to keep it). The ``rerun`` binary of the rerun-sdk wheel serves its web viewer and the recording
(``rerun --serve-web``); Debian's Chromium (``/usr/bin/chromium`` and ``/usr/bin/chromedriver``, driven by
Selenium) renders it with WebGL 2 on SwiftShader, its software GPU. The native viewer's ``--headless
--screenshot-to`` does not work here: it panics with "Failed to get render context" on llvmpipe. The page is
photographed once two shots a few seconds apart are the same (the viewer has loaded everything and drawn it), at
the end of the timeline: every contact and outcome shown, the objects where they came to rest.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist")
"""Headless Chromium with WebGL 2 on SwiftShader (the web viewer falls back to WebGL where WebGPU has no adapter)."""
SETTLE, TIMEOUT = 4.0, 180.0
"""Seconds between the shots compared, and the most seconds to wait for the page to be drawn."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(url: str, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2):
                return
        except OSError:
            if time.monotonic() > deadline:
                raise SystemExit(f"the web viewer did not answer at {url} within {seconds:.0f} s") from None
            time.sleep(0.5)


def serve(recording: Path) -> tuple[subprocess.Popen, str]:
    """``rerun --serve-web`` of ``recording`` (the ``rerun`` beside this Python, in a session of its own), and the
    viewer's page address."""
    rerun = Path(sys.executable).with_name("rerun")
    if not rerun.exists():
        raise SystemExit(f"no {rerun}: pip install 'bila[rerun]' (the rerun-sdk wheel ships the viewer)")
    web, grpc = _free_port(), _free_port()
    server = subprocess.Popen([str(rerun), "--serve-web", "--web-viewer-port", str(web), "--port", str(grpc),
                               str(recording)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)
    page = f"http://127.0.0.1:{web}"
    try:
        _wait_for(page, 30)
    except BaseException:  # SystemExit on a timeout: no server is left behind
        os.killpg(server.pid, signal.SIGTERM)
        raise
    return server, f"{page}/?url={urllib.parse.quote(f'rerun+http://127.0.0.1:{grpc}/relay', safe='')}"


def photograph(page: str, out: Path, width: int, height: int) -> None:
    """Open ``page`` in headless Chromium and save it to ``out`` once it stops changing."""
    if not (CHROMIUM.exists() and CHROMEDRIVER.exists()):
        raise SystemExit(f"no {CHROMIUM} or {CHROMEDRIVER}: apt-get install chromium chromium-driver")
    from selenium import webdriver
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    profile = tempfile.mkdtemp(prefix="bila-chromium-")
    for flag in (*CHROMIUM_FLAGS, f"--window-size={width},{height}", f"--user-data-dir={profile}"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(executable_path=str(CHROMEDRIVER)), options=options)
    try:  # the page's own size (a window's includes what the browser draws around it)
        driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                               {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
        driver.get(page)
        deadline, last = time.monotonic() + TIMEOUT, b""
        while True:
            time.sleep(SETTLE)
            try:
                shot = driver.get_screenshot_as_png()
            except TimeoutException:  # the software renderer is busy drawing: try again
                shot = b""
            if shot and shot == last:
                break
            if time.monotonic() > deadline:
                raise SystemExit(f"the viewer was still changing after {TIMEOUT:.0f} s; no screenshot written")
            last = shot
        out.write_bytes(shot)
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", help="dataset folder")
    parser.add_argument("--episode", type=int, required=True, help="episode index")
    parser.add_argument("--out", type=Path, required=True, help="PNG file to write")
    parser.add_argument("--rrd", type=Path, help="also keep the recording here (default: a temporary file)")
    parser.add_argument("--size", default="1600x1000", help="window size WIDTHxHEIGHT (default 1600x1000)")
    args = parser.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from bila_sim.report.rerun import episode_recording

    width, height = (int(v) for v in args.size.split("x"))
    with tempfile.TemporaryDirectory(prefix="bila-rerun-") as folder:
        recording = args.rrd or Path(folder) / f"{args.episode}.rrd"
        print(episode_recording(args.dir, args.episode, recording).line())
        server, page = serve(recording)
        try:
            photograph(page, args.out, width, height)
        finally:  # the wrapper script and the viewer binary it starts: its session's process group
            os.killpg(server.pid, signal.SIGTERM)
            server.wait(10)
    print(f"wrote {args.out} ({width}x{height})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
