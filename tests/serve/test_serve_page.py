"""The web page in a real headless browser (Debian's Chromium and its driver): load it, drop
a BVH file, see the hits and their animated stick figures, filter by label, open a hit beside
the query, download its file, pick a stored clip; search inside takes (segment hits with their
time ranges, a stretch played); screenshots of each step.

Without Chromium the test is skipped, unless ``BIPED_REQUIRE_BROWSER=1`` (CI sets it): then
it fails. ``BIPED_SCREENSHOTS=FOLDER`` also copies the screenshots there (docs/results/serve).
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import httpx
import pytest

from support import bvh_library

from engine.serve.process import ServerProcess

CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--window-size=1280,900")
WAIT_S = 60.0

#: Pixels of a figure a canvas must show above its ground line (a 220 px square; a stick
#: figure's bones cover a few hundred): fewer means nothing but the ground line was drawn.
MIN_FIGURE_PIXELS = 150
FIGURE_PIXELS = """
const canvas = arguments[0], ctx = canvas.getContext('2d');
const rows = Math.floor(canvas.height * 0.85);  /* above the ground line (at 0.88 of the height) */
const data = ctx.getImageData(0, 0, canvas.width, rows).data;
let drawn = 0, sum = 0;
for (let i = 3; i < data.length; i += 4) if (data[i] > 0) { drawn++; sum += (i * 31 + data[i - 1]) % 1000003; }
return [drawn, sum];
"""


def browser_or_skip():
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not p.exists()]
    if missing:
        message = f"no headless browser: {', '.join(missing)} missing (apt-get install chromium chromium-driver)"
        if os.environ.get("BIPED_REQUIRE_BROWSER") == "1":
            pytest.fail(message + "; BIPED_REQUIRE_BROWSER=1 asks for it")
        pytest.skip(message)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in FLAGS:
        options.add_argument(flag)
    return webdriver, options, Service(str(CHROMEDRIVER))


@pytest.fixture
def browser(tmp_path):
    webdriver, options, service = browser_or_skip()
    options.add_argument(f"--user-data-dir={tmp_path / 'profile'}")
    driver = webdriver.Chrome(service=service, options=options)
    try:
        yield driver
    finally:
        driver.quit()


def wait_for(condition, what: str):
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        found = condition()
        if found:
            return found
        time.sleep(0.1)
    pytest.fail(f"the page did not show {what} within {WAIT_S:.0f} s")


def figure_pixels(driver, canvas) -> tuple[int, int]:
    drawn, checksum = driver.execute_script(FIGURE_PIXELS, canvas)
    return int(drawn), int(checksum)


def drawn_cards(driver, selector: str = ".hit[data-id]"):
    """The hit cards once every one shows a figure (None before: the grid is drawn again when
    the hits' poses arrive, so a card found may be gone a moment later)."""
    from selenium.common.exceptions import StaleElementReferenceException

    try:
        cards = driver.find_elements("css selector", selector)
        drawn = cards and all(figure_pixels(driver, c.find_element("tag name", "canvas"))[0] >= MIN_FIGURE_PIXELS
                              for c in cards)
    except StaleElementReferenceException:
        return None
    return cards if drawn else None


def kept(shots: Path) -> None:
    """Check the screenshots are real pictures (not an empty page); copy them to
    ``$BIPED_SCREENSHOTS`` when set."""
    for shot in shots.iterdir():
        assert shot.stat().st_size > 10_000
    if os.environ.get("BIPED_SCREENSHOTS"):
        target = Path(os.environ["BIPED_SCREENSHOTS"])
        target.mkdir(parents=True, exist_ok=True)
        for shot in shots.iterdir():
            shutil.copy(shot, target / shot.name)


def test_drop_a_file_watch_the_hits_open_one_and_download_it(browser, tmp_path):
    from bench.accuracy import render_synthetic
    from selenium.webdriver.support.ui import Select

    db, files = bvh_library(tmp_path, 16)
    (query,) = render_synthetic(tmp_path / "query", 1, seed=31)  # a walk that is not stored
    shots = tmp_path / "screenshots"
    shots.mkdir()
    with ServerProcess(db, env={"BIPED_TOKEN": None}) as server:
        browser.get(server.url + "/")
        wait_for(lambda: "16 motions" in browser.find_element("id", "info").text, "the library's size")
        browser.find_element("id", "k").clear()
        browser.find_element("id", "k").send_keys("8")
        browser.find_element("id", "file-input").send_keys(str(query))
        cards = wait_for(lambda: drawn_cards(browser), "8 hits with drawn stick figures")
        assert len(cards) == 8
        query_card = browser.find_element("css selector", ".query-card canvas")
        assert figure_pixels(browser, query_card)[0] >= MIN_FIGURE_PIXELS
        first = cards[0].find_element("tag name", "canvas")
        before = figure_pixels(browser, first)[1]
        wait_for(lambda: figure_pixels(browser, first)[1] != before, "the figures moving")
        texts = [c.text.split("\n") for c in cards]
        assert [t[0] for t in texts] == [f"#{i}" for i in range(1, 9)]
        distances = [float(t[3]) for t in texts]
        assert distances == sorted(distances)
        expected = httpx.post(f"{server.url}/api/query", params={"k": 8}, content=query.read_bytes(), timeout=60).json()
        assert [int(c.get_attribute("data-id")) for c in cards] == [h["id"] for h in expected["hits"]]
        browser.save_screenshot(str(shots / "hits.png"))

        labels = {t[2] for t in texts}
        label = sorted(labels)[0]
        Select(browser.find_element("id", "label")).select_by_value(label)
        filtered = wait_for(lambda: drawn_cards(browser), f"hits labelled {label}")
        assert {c.text.split("\n")[2] for c in filtered} == {label} and len(filtered) <= len(cards)
        Select(browser.find_element("id", "label")).select_by_value("")
        cards = wait_for(lambda: drawn_cards(browser), "all hits again")

        cards[0].click()
        detail = browser.find_element("id", "detail")
        wait_for(lambda: "open" in detail.get_attribute("class"), "the hit opened")
        for side in ("detail-query", "detail-hit"):
            canvas = browser.find_element("id", side)
            wait_for(lambda: figure_pixels(browser, canvas)[0] >= MIN_FIGURE_PIXELS, f"the {side} figure")
        assert "whole clip" in browser.find_element("id", "detail-range").text
        link = browser.find_element("id", "download").get_attribute("href")
        hit_id = int(cards[0].get_attribute("data-id"))
        assert link == f"{server.url}/api/motions/{hit_id}/file"
        browser.save_screenshot(str(shots / "detail.png"))
        stored = httpx.get(f"{server.url}/api/motions/{hit_id}", params={"poses": 0}).json()
        assert httpx.get(link).content == Path(stored["file"]).read_bytes()
        browser.find_element("id", "close").click()

        Select(browser.find_element("id", "stored")).select_by_value("3")
        wait_for(lambda: "stored motion 3" in browser.find_element("id", "status").text, "a stored clip's query")
        cards = wait_for(lambda: drawn_cards(browser), "the stored clip's hits")
        assert 3 not in [int(c.get_attribute("data-id")) for c in cards]
        browser.save_screenshot(str(shots / "stored.png"))

        browser.find_element("id", "file-input").send_keys(str(tmp_path / "library.db"))
        wait_for(lambda: "not a motion file" in browser.find_element("id", "status").text, "the error of a bad file")
    kept(shots)


#: What the page shows of a segment's time range: "0.50-1.50 s".
def seconds(start_s: float, end_s: float) -> str:
    return f"{start_s:.2f}-{end_s:.2f} s"


def test_search_inside_takes_shows_time_ranges_and_plays_only_the_stretch(browser, tmp_path):
    """A library cut into windows: the segments toggle on, a stretch of the query given, a
    dropped file's hits are windows, each card with its time range, and the detail view
    plays the hit only within its range (the timeline's marker never leaves the span)."""
    from bench.accuracy import render_synthetic
    from engine.cli import main

    db, _ = bvh_library(tmp_path, 12, seed=2024)
    assert main(["windows", str(db), "--window", "1.0", "--hop", "0.5", "--quiet"]) == 0  # clips are 1-3 s
    (query,) = render_synthetic(tmp_path / "query", 1, seed=31)
    shots = tmp_path / "screenshots"
    shots.mkdir()
    with ServerProcess(db, env={"BIPED_TOKEN": None}) as server:
        browser.get(server.url + "/")
        wait_for(lambda: "12 motions" in browser.find_element("id", "info").text, "the library's size")
        assert "windows" in browser.find_element("id", "segment-note").text
        browser.find_element("id", "k").clear()
        browser.find_element("id", "k").send_keys("6")
        browser.find_element("id", "segments").click()
        for name, value in (("from", "0.2"), ("to", "1.2")):
            browser.find_element("id", name).send_keys(value)
        browser.find_element("id", "file-input").send_keys(str(query))
        cards = wait_for(lambda: drawn_cards(browser), "6 segment hits with drawn stick figures")
        expected = httpx.post(f"{server.url}/api/query", params={"k": 6, "segments": 1, "from": 0.2, "to": 1.2},
                              content=query.read_bytes(), timeout=60).json()
        assert [int(c.get_attribute("data-id")) for c in cards] == [h["id"] for h in expected["hits"]]
        shown = [c.find_element("class name", "when").text for c in cards]
        assert shown == [seconds(h["start_s"], h["end_s"]) for h in expected["hits"]]
        query_range = seconds(expected["query_start_s"], expected["query_end_s"])
        assert query_range in browser.find_element("css selector", ".query-card .when").text
        assert "segments" in browser.find_element("id", "status").text
        browser.save_screenshot(str(shots / "segments.png"))

        def length_s(motion_id: int) -> float:
            times = httpx.get(f"{server.url}/api/motions/{motion_id}", params={"poses": 0}).json()["times_s"]
            return times[-1] - times[0]

        # a hit that is a part of its clip, not the whole of it, so the span is narrower than the timeline
        chosen = next(i for i, h in enumerate(expected["hits"]) if h["end_s"] - h["start_s"] < length_s(h["id"]) - 0.1)
        cards[chosen].click()
        detail = browser.find_element("id", "detail")
        wait_for(lambda: "open" in detail.get_attribute("class"), "the segment hit opened")
        hit = expected["hits"][chosen]
        assert seconds(hit["start_s"], hit["end_s"]) in browser.find_element("id", "detail-range").text
        assert query_range in browser.find_element("id", "detail-query-name").text
        for side in ("detail-query", "detail-hit"):
            canvas = browser.find_element("id", side)
            wait_for(lambda: figure_pixels(browser, canvas)[0] >= MIN_FIGURE_PIXELS, f"the {side} figure")
        span = browser.find_element("id", "timeline-span")
        low = float(span.value_of_css_property("left").rstrip("px"))
        high = low + float(span.value_of_css_property("width").rstrip("px"))
        whole = float(browser.find_element("id", "timeline").value_of_css_property("width").rstrip("px"))
        assert high - low < whole - 10  # the span is a part of the timeline
        marks = set()
        deadline = time.monotonic() + 3.0  # more than one loop of a 1 s window and its rest
        while time.monotonic() < deadline:
            mark = float(browser.find_element("id", "timeline-now").value_of_css_property("left").rstrip("px"))
            assert low - 1.0 <= mark <= high + 1.0, (low, mark, high)  # a pixel of rounding
            marks.add(round(mark))
            time.sleep(0.05)
        assert len(marks) > 3  # it plays
        browser.save_screenshot(str(shots / "segment-detail.png"))
    kept(shots)
