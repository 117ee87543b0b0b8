"""``bila-sim browse``: the static site of a dataset and a trained run, tested in headless Chromium; its escaping,
the caption highlights, the pictures' text (wrapped labels, the sheet's timeline), and the episode's futures and
counterfactual placements (``--foresee``).

The Chromium test drives Debian's /usr/bin/chromium through /usr/bin/chromedriver with Selenium (nothing is
downloaded) and skips, saying why, where they are missing. With ``BILA_BROWSE_SCREENSHOT=docs/browse.png`` it
saves the index it opened there, and the episode page beside it (``browse-episode.png``).
"""

from __future__ import annotations

import dataclasses
import functools
import http.server
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from bila_sim.data import DatasetDir
from bila_sim.data.run_outputs import evaluation_split
from bila_sim.errors import BilaError
from bila_sim.facts import OUTCOME_KINDS, OUTCOME_VERBS, Outcome
from bila_sim.language import Caption
from bila_sim.report.browse import caption_spans, read_run
from bila_sim.report.rerun import rerun_unavailable
from bila_sim.report.sheet import sheet_figure, timeline_rows
from bila_sim.report.site import SiteWriter, highlighted, script_json, style_sheet
from bila_sim.report.views import CaptionView, EpisodeView, distinct_labels
from bila_sim.viz.colours import OUTCOME_COLOURS
from bila_sim.viz.preview import LABEL_HEIGHT, label, wrap_pixels

CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
HOSTILE = '</script><script>window.pwned = 1</script><img src=x onerror="window.pwned = 2"> & "q" <!--'
SENTENCE = ("When the robot places the held toy block on the desk, it will hit the vase, and the vase will topple "
            "the baby bottle and fall over, while the robot's arm will brush against the vase.")


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bila_sim.cli", *args], capture_output=True, text=True)


# ---- fixtures: a trained, evaluated captioner run and the site ----------------------------------------


@pytest.fixture(scope="module")
def run(tiny_data, tmp_path_factory, request) -> Path | None:
    """A captioner trained one epoch on the tiny dataset (with the session's tiny CAM), evaluated on test,
    with its CAM outputs and error categories; None without torch (the site is then tested without runs)."""
    try:
        import torch  # noqa: F401
    except ImportError:
        return None
    from bila_model.evaluate import evaluate
    from bila_model.experiments.outputs import write_outputs
    from bila_model.train import TrainOptions, train_captioner

    cam = request.getfixturevalue("tiny_cam")
    out = tmp_path_factory.mktemp("browse-run") / "nnfcm"
    train_captioner(tiny_data, cam, out, TrainOptions(epochs=1, batch_size=8), progress=False)
    evaluate(out, "test", progress=False)
    write_outputs(out, "test", progress=False)
    return out


@pytest.fixture(scope="module")
def site(tiny_data, run, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("browse") / "site"
    done = _cli("browse", str(tiny_data), "--out", str(out), "--workers", "2", *(["--run", str(run)] if run else []))
    assert done.returncode == 0, done.stderr
    assert re.search(r"wrote .*: \d+ episode pages, \d+ clips \(\d+ rendered, 0 reused\)", done.stdout), done.stdout
    assert ("Rerun recordings" in done.stdout) == (rerun_unavailable() is None), done.stdout
    return out


@pytest.fixture(scope="module")
def hostile_site(tiny_data, tmp_path_factory) -> tuple[Path, int]:
    """A site of one episode whose captions and names carry markup and script, written by the site writer."""
    data = DatasetDir(tiny_data)
    k = data.splits()["caption"]["train"][0]
    record = dataclasses.replace(data.record(k), room=HOSTILE, target=HOSTILE,
                                 captions=(Caption("en", HOSTILE, (0,)), Caption("ja", HOSTILE, ())))
    out = tmp_path_factory.mktemp("hostile") / "site"
    writer = SiteWriter(out, HOSTILE, [k], notes=[HOSTILE])
    writer.episode(EpisodeView(record, ("caption/train",), {i.id: HOSTILE for i in record.instances},
                               tuple(CaptionView(c.lang, c.text, c.stated, ((0, 9, "hit"),)) for c in record.captions)))
    writer.finish()
    return out, k


@pytest.fixture(scope="module")
def foresee_site(tiny_data, tmp_path_factory) -> tuple[Path, int]:
    """A site of two cam/test episodes with their counterfactual placements (3 candidates, 1 rollout each), and
    the first of them."""
    out = tmp_path_factory.mktemp("foresee") / "site"
    done = _cli("browse", str(tiny_data), "--out", str(out), "--no-clips", "--split", "cam/test", "--limit", "2",
                "--foresee", "3", "--foresee-rollouts", "1")
    assert done.returncode == 0 and "2 pages with counterfactual placements" in done.stdout, done.stderr
    return out, sorted(DatasetDir(tiny_data).splits()["cam"]["test"])[0]


# ---- pictures: text wraps, the timeline's labels fit and do not overlap --------------------------------


def test_labels_wrap_long_sentences_and_keep_short_ones_as_they_were():
    image = np.zeros((40, 224, 3), np.uint8)
    short = label(image, "p(collision) = 0.53")
    old = np.full((LABEL_HEIGHT, 224, 3), 255, np.uint8)  # the one-line bar as it always was drawn
    cv2.putText(old, "p(collision) = 0.53", (4, LABEL_HEIGHT - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1,
                cv2.LINE_AA)
    assert np.array_equal(short[40:], old)
    long = label(image, SENTENCE)
    lines = wrap_pixels(SENTENCE, 224 - 8, lambda t: cv2.getTextSize(t, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)[0][0])
    assert len(lines) >= 4 and " ".join(lines) == SENTENCE
    assert long.shape == (40 + LABEL_HEIGHT * len(lines), 224, 3)
    bar = long[40:]
    assert (bar[:, -3:] == 255).all()  # nothing reaches the right edge: the text wrapped instead of running off
    assert (bar[-LABEL_HEIGHT:] < 128).any()  # the last line is drawn
    ja = label(image, "把持している積み木は花瓶に当たって、その花瓶が哺乳瓶をひっくり返して倒れるでしょう。" * 2)
    assert ja.shape[0] >= 40 + 3 * LABEL_HEIGHT and (ja[40:, -3:] == 255).all() and (ja[40:] < 128).any()
    assert wrap_pixels("", 100, len) == [""] and wrap_pixels("abcdefgh", 3, len) == ["abc", "def", "gh"]


def test_the_sheets_timeline_labels_fit_and_do_not_overlap(tiny_data):
    data = DatasetDir(tiny_data)
    k = max(data.splits()["caption"]["train"], key=lambda i: len(data.record(i).events))
    record = data.record(k)
    long = dataclasses.replace(record, instances=tuple(dataclasses.replace(i, name=f"{i.name}_with_a_long_name")
                                                       for i in record.instances),
                               outcomes=tuple(Outcome("tips_over", i, -1, 100, -1) for i in range(4, 10)))
    fig = sheet_figure(long, {record.first_hit_step: record.rgb, record.steps - 1: record.rgb}, True)
    renderer = fig.canvas.get_renderer()
    width, height = fig.canvas.get_width_height()
    assert (width, height) == (1300, 1100)
    wanted = {text for _, text, _ in timeline_rows(long, distinct_labels(long.names))}  # two candles: "candle #7"
    boxes = [t.get_window_extent(renderer) for ax in fig.axes for t in ax.texts if t.get_text() in wanted]
    assert len(boxes) == len(wanted) >= 6 + 1
    for box in boxes:
        assert 0 <= box.x0 and box.x1 <= width and 0 <= box.y0 and box.y1 <= height
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert not a.overlaps(b), (a, b)
    assert [kind for kind, _, _ in timeline_rows(long, long.names)].count("outcome") == 6  # one row each


# ---- highlights and escaping ------------------------------------------------------------------------------


def test_caption_spans_mark_the_phrases_and_the_names():
    spans = caption_spans(SENTENCE, "en", ["toy_block", "vase", "baby_bottle", "forearm"])
    said = {(SENTENCE[a:b], cls) for a, b, cls in spans}
    assert {("toy block", "object"), ("vase", "object"), ("baby bottle", "object"),
            ("robot's arm", "object")} <= said
    assert ("hit", "hit") in said and ("brush against", "hit") in said
    assert any(cls == "tips_over" and text.startswith("fall over") for text, cls in said)
    assert any(cls == "tips_over" and text.startswith("topple") for text, cls in said)
    ja = "把持している積み木は花瓶に当たるでしょう。"
    spans = {(ja[a:b], cls) for a, b, cls in caption_spans(ja, "ja", ["toy_block", "vase"])}
    assert {("積み木", "object"), ("花瓶", "object")} <= spans and any(c == "hit" for _, c in spans)
    html = highlighted(CaptionView("en", "the <b> will hit the vase", (), ((13, 21, "hit"), (21, 25, "object"))))
    assert html == 'the &lt;b&gt; will <span class="k-hit">hit the </span><span class="obj">vase</span>'


def test_every_outcome_kind_has_one_colour_and_one_label_and_the_style_sheet_has_them():
    assert list(OUTCOME_COLOURS) == [*OUTCOME_KINDS, "safe"] and set(OUTCOME_VERBS) == set(OUTCOME_KINDS)
    sheet = style_sheet()
    for kind, colour in OUTCOME_COLOURS.items():
        assert f"--{kind}: {colour};" in sheet and f".k-{kind} {{ background: var(--{kind}); }}" in sheet
    assert "$" not in sheet and max(len(line) for line in sheet.splitlines()) <= 120


def test_text_from_the_data_is_escaped(hostile_site):
    out, k = hostile_site
    blob = script_json({"t": HOSTILE})
    assert "<" not in blob and ">" not in blob and json.loads(blob) == {"t": HOSTILE}
    for page in (out / "index.html", out / "episodes" / f"{k}.html"):
        text = page.read_text(encoding="utf-8")
        assert "<script>window.pwned" not in text and "<img src=x" not in text and "<!--" not in text
        assert "&lt;/script&gt;&lt;script&gt;window.pwned = 1&lt;/script&gt;" in text
    index = (out / "index.html").read_text(encoding="utf-8")
    data = re.search(r'<script type="application/json" id="site-data">(.*?)</script>', index, re.S).group(1)
    assert HOSTILE.lower() in json.loads(data)["episodes"][0]["text"]


# ---- the site as files -------------------------------------------------------------------------------------


def test_the_site_has_a_page_a_clip_and_pictures_per_episode(site, tiny_data, run):
    data = DatasetDir(tiny_data)
    episodes = sorted(k for parts in data.splits()["cam"].values() for k in parts)  # every accepted episode
    assert sorted(int(p.stem) for p in (site / "episodes").glob("*.html")) == episodes
    assert sorted(int(p.stem) for p in (site / "clips").glob("*.webm")) == episodes
    assert all((site / "img" / str(k) / "segmentation.png").exists() for k in episodes)
    if rerun_unavailable() is None:  # each page links the Rerun recording made in its clip's replay
        assert sorted(int(p.stem) for p in (site / "rerun").glob("*.rrd")) == episodes
        for k in episodes:
            assert f'href="../rerun/{k}.rrd"' in (site / "episodes" / f"{k}.html").read_text(encoding="utf-8")
            assert json.loads((site / "clips" / f"{k}.json").read_text(encoding="utf-8"))["recording"] is True
    index = (site / "index.html").read_text(encoding="utf-8")
    assert index.count('class="card"') == len(episodes) and f"{len(episodes)} of {len(episodes)} episodes" in index
    if run is None:
        pytest.skip("no trained run (needs bila[model]): the model pages are not tested")
    (evaluation,) = read_run(run)
    ranking = (site / "runs" / f"{evaluation.evaluation.id}.html").read_text(encoding="utf-8")
    order = [int(k) for k in re.findall(r'<td class="num" data-value="(\d+)"><a href="../episodes/\d+.html">',
                                        ranking)]
    cider = {k: s["CIDEr-D"] for k, s in evaluation.scores.items()}
    assert order == sorted(cider, key=lambda k: (cider[k], k))  # worst first
    k = order[0]
    page = (site / "episodes" / f"{k}.html").read_text(encoding="utf-8")
    p, _ = evaluation.cam[k]
    assert f"p(collision) <b>{p:.2f}</b>" in page and evaluation.categories[k][0] in page
    assert (site / "img" / str(k) / f"cam-{evaluation.evaluation.id}.jpg").exists()
    words = evaluation.predictions[k].split()[:3]
    assert all(w in re.sub(r"<[^>]+>", "", page) for w in words)


def test_browsing_again_reuses_the_clips_and_bad_requests_are_refused(site, tiny_data, run, tmp_path):
    runs = ["--run", str(run)] if run else []
    done = _cli("browse", str(tiny_data), "--out", str(tmp_path / "small"), "--no-clips", "--limit", "2", *runs)
    assert done.returncode == 0 and "2 episode pages, 0 clips" in done.stdout, done.stderr
    assert not list((tmp_path / "small" / "clips").iterdir())
    done = _cli("browse", str(tiny_data), "--out", str(tmp_path / "small"), "--no-clips", "--limit", "1")
    assert done.returncode == 0 and len(list((tmp_path / "small" / "episodes").iterdir())) == 1  # none left over
    assert len(list((tmp_path / "small" / "img").iterdir())) == 1
    lost = sorted((site / "rerun").glob("*.rrd"))[:1]  # a current clip whose recording is gone is made again
    for recording in lost:
        recording.unlink()
    done = _cli("browse", str(tiny_data), "--out", str(site), "--workers", "2", *runs)
    assert done.returncode == 0 and f"({len(lost)} rendered," in done.stdout, done.stderr
    assert all(recording.exists() for recording in lost)
    for args, message in [(["--split", "nope"], "not a split"), (["--limit", "0"], "at least 1"),
                          (["--run", str(tmp_path)], "not a run folder")]:
        done = _cli("browse", str(tiny_data), "--out", str(tmp_path / "s"), "--no-clips", *args)
        assert done.returncode == 2 and message in done.stderr and done.stderr.count("\n") == 1, done.stderr
    with pytest.raises(BilaError, match="does not exist"):
        SiteWriter(tmp_path / "no" / "site", "t", [])


def test_pages_show_the_futures_and_with_foresee_the_candidates_as_a_risk_map(foresee_site, site, tiny_data):
    out, k = foresee_site
    data = DatasetDir(tiny_data)
    futures = data.futures(k)
    page = (out / "episodes" / f"{k}.html").read_text(encoding="utf-8")
    assert f"{len(futures.noisy)} noisy rollouts of the stored plan" in page
    assert f"p(collision) <b>{futures.p('collision'):.2f}</b>" in page
    assert page.count('<tr class="candidate">') == 3 and page.count('<tr class="stored">') == 1
    risk_map = cv2.imread(str(out / "img" / str(k) / "risk-map.png"))[..., ::-1]
    assert risk_map.shape == (448, 448, 3)
    u, v = (int(round(2 * float(x))) for x in data.record(k).placement_pixel)
    assert (risk_map[v, u] == 255).all()  # the stored plan's white cross
    plain = (site / "episodes" / f"{k}.html").read_text(encoding="utf-8")  # built without --foresee
    assert 'id="futures"' in plain and 'id="foresight"' not in plain
    assert not (site / "img" / str(k) / "risk-map.png").exists()
    bare = next(j for j in data.splits()["cam"]["train"] if data.futures(j) is None)  # training: no rollouts
    assert 'id="futures"' not in (site / "episodes" / f"{bare}.html").read_text(encoding="utf-8")


# ---- in a real browser ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def browser():
    if not (CHROMIUM.exists() and CHROMEDRIVER.exists()):
        pytest.skip(f"no {CHROMIUM} or {CHROMEDRIVER}: install Debian's chromium and chromium-driver (.ci/run does)")
    webdriver = pytest.importorskip("selenium.webdriver", reason="the browser test needs selenium (bila[dev])")
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    profile = tempfile.mkdtemp(prefix="bila-chromium-")
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
                 "--disable-quic", "--disable-extensions", "--autoplay-policy=no-user-gesture-required",
                 f"--user-data-dir={profile}", "--window-size=1280,900"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=str(CHROMEDRIVER)), options=options)
    driver.set_script_timeout(30)
    try:
        yield driver
    finally:
        driver.quit()


@pytest.fixture(scope="module")
def server(site, hostile_site):
    """A static file server on 127.0.0.1 for the folder holding both sites."""
    root = site.parent.parent
    handler = functools.partial(_QuietHandler, directory=str(root))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    try:
        yield root, f"http://127.0.0.1:{httpd.server_port}"
    finally:
        httpd.shutdown()
        httpd.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


def _errors(driver) -> list[dict]:
    return [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]


def _url(server, path: Path) -> str:
    root, base = server
    return f"{base}/{path.relative_to(root).as_posix()}"


def test_the_site_works_in_chromium(browser, server, site, tiny_data, run):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select, WebDriverWait

    data = DatasetDir(tiny_data)
    episodes = sorted(k for parts in data.splits()["cam"].values() for k in parts)
    safe = [k for k in episodes if not data.record(k).collision]
    browser.get(_url(server, site / "index.html"))
    count = browser.find_element(By.ID, "count")
    assert count.text == f"{len(episodes)} of {len(episodes)} episodes"
    assert _errors(browser) == []
    shot = os.environ.get("BILA_BROWSE_SCREENSHOT")
    if shot:
        time.sleep(0.5)  # thumbnails
        browser.save_screenshot(shot)
    Select(browser.find_element(By.CSS_SELECTOR, 'select[data-filter="collision"]')).select_by_value("no")
    WebDriverWait(browser, 5).until(lambda d: count.text != f"{len(episodes)} of {len(episodes)} episodes")
    assert count.text == f"{len(safe)} of {len(episodes)} episodes"
    visible = [c for c in browser.find_elements(By.CSS_SELECTOR, ".card") if c.is_displayed()]
    assert sorted(int(c.get_attribute("data-episode")) for c in visible) == safe
    option = browser.find_element(By.CSS_SELECTOR, 'select[data-filter="collision"] option[value="no"]')
    assert option.text == f"safe ({len(safe)})"
    assert "collision=no" in browser.current_url  # the filters are in the address, for links and back
    search = browser.find_element(By.ID, "search")
    search.send_keys("without")
    assert int(count.text.split()[0]) <= len(safe)
    search.clear()
    visible[0].click()
    WebDriverWait(browser, 10).until(lambda d: "/episodes/" in d.current_url)
    _check_video(browser)
    assert _errors(browser) == []
    browser.back()
    WebDriverWait(browser, 10).until(lambda d: d.find_element(By.ID, "count").text.startswith(f"{len(safe)} of"))
    if run is None:
        return
    (evaluation,) = read_run(run)
    worst = min(evaluation.scores, key=lambda k: (evaluation.scores[k]["CIDEr-D"], k))
    browser.get(_url(server, site / "runs" / f"{evaluation.evaluation.id}.html"))
    first = browser.find_element(By.CSS_SELECTOR, "table.ranking tbody tr td:nth-child(2) a")
    assert first.text == f"#{worst}"
    first.click()
    WebDriverWait(browser, 10).until(lambda d: d.current_url.endswith(f"/episodes/{worst}.html"))
    outputs = browser.find_element(By.CSS_SELECTOR, ".outputs").text
    assert "p(collision)" in outputs and evaluation.categories[worst][0] in outputs
    _check_video(browser)
    if shot:
        browser.set_window_size(1280, min(browser.execute_script("return document.body.scrollHeight") + 200, 5000))
        browser.save_screenshot(str(Path(shot).with_name(Path(shot).stem + "-episode.png")))
        browser.set_window_size(1280, 900)
    assert _errors(browser) == []


def _check_video(browser) -> None:
    state = browser.execute_async_script("""
        const done = arguments[arguments.length - 1];
        const v = document.getElementById("clip");
        v.muted = true;
        const report = () => done({ready: v.readyState, duration: v.duration, time: v.currentTime,
                                   error: v.error ? v.error.code : null});
        v.play().then(() => setTimeout(report, 700)).catch((e) => done({failed: String(e)}));
    """)
    assert state.get("error") is None and "failed" not in state, state
    assert state["ready"] >= 3 and state["duration"] > 0 and state["time"] > 0, state


def test_the_risk_map_and_its_table_work_in_chromium(browser, server, foresee_site):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    out, k = foresee_site
    browser.get(_url(server, out / "episodes" / f"{k}.html"))
    loaded = "const i = document.querySelector('#foresight img'); return i.complete ? i.naturalWidth : 0;"
    WebDriverWait(browser, 10).until(lambda d: d.execute_script(loaded) > 0)
    assert browser.execute_script(loaded) == 448
    table = browser.find_element(By.CSS_SELECTOR, "#foresight table.candidates")
    assert len(table.find_elements(By.CSS_SELECTOR, "tbody tr")) == 4
    for th in table.find_elements(By.CSS_SELECTOR, "th"):
        if th.text == "attention":
            th.click()
    cells = table.find_elements(By.CSS_SELECTOR, "tbody tr td:nth-child(2)")
    values = [float(c.get_attribute("data-value")) for c in cells]
    assert values == sorted(values) and "p(collision)" in browser.find_element(By.ID, "futures").text
    assert _errors(browser) == []


def test_markup_in_the_data_shows_as_text_in_chromium(browser, server, hostile_site):
    from selenium.webdriver.common.by import By

    out, k = hostile_site
    for page in (out / "index.html", out / "episodes" / f"{k}.html"):
        browser.get(_url(server, page))
        assert browser.execute_script("return window.pwned === undefined")
        assert HOSTILE in browser.find_element(By.TAG_NAME, "body").text
        assert _errors(browser) == []


def test_an_evaluation_of_another_pipeline_is_read_with_its_split():
    assert [evaluation_split(n) for n in ("test-beam1", "val-beam3", "caption_mixed-test-beam1",
                                          "test-table-nnfcm")] == ["test", "val", "test", "test"]
