"""The report in a real headless Chromium (Selenium and Debian's chromium + chromedriver): no console errors, every
section present, a 3-D view that is drawn and turns when dragged.

The Unity Hall report is the one ``raybundle sfm`` writes at the end of the main job (run here once per session);
the templeSparseRing one is made from the committed run in tests/data.
"""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import raybundle
from raybundle.report.html import SECTIONS

REPO = Path(__file__).resolve().parents[2]
UNITY = REPO / "data" / "unityhall"
CHROMIUM = next((p for p in map(shutil.which, ("chromium", "chromium-browser")) if p), None)
CHROMEDRIVER = shutil.which("chromedriver")
# A page under test must be drawn within this long; the load of a shared CI machine is allowed for.
READY_TIMEOUT_S = 180


def _chrome():
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (the dev extra)")
    from selenium.webdriver.chrome.service import Service

    if CHROMIUM is None or CHROMEDRIVER is None:
        pytest.skip("no headless browser: install Debian's chromium and chromium-driver (apt-get install chromium "
                    "chromium-driver) to run the browser tests")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    # WebGL in software (SwiftShader): CI machines have no GPU.
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1400,1000",
                "--enable-unsafe-swiftshader", "--use-angle=swiftshader"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)


@pytest.fixture(scope="module")
def browser():
    driver = _chrome()
    yield driver
    driver.quit()


@pytest.fixture(scope="module")
def unity_report(tmp_path_factory) -> Path:
    """report.html of ``raybundle sfm data/unityhall --calibration ...``, written by sfm itself."""
    if not UNITY.is_dir():
        pytest.skip("the sample images are not in data/unityhall")
    out = tmp_path_factory.mktemp("unity")
    src = str(Path(raybundle.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-m", "raybundle.cli", "sfm", str(UNITY), "-o", str(out),
                           "--calibration", str(UNITY / "calibration.txt"), "--quiet", "--no-plot"],
                          capture_output=True, text=True, env=env, timeout=900, check=False)
    assert proc.returncode == 0, proc.stderr
    assert (out / "report.html").is_file()
    return out / "report.html"


@pytest.fixture(scope="module")
def temple_report(tmp_path_factory) -> Path:
    from raybundle.report import write_report

    from .conftest import DATA, TEMPLE_RUN

    out = tmp_path_factory.mktemp("temple") / "run"
    shutil.copytree(TEMPLE_RUN, out)
    text = (out / "report.json").read_text().replace('"../middlebury_templeSparseRing"',
                                                     f'"{DATA / "middlebury_templeSparseRing"}"')
    (out / "report.json").write_text(text)
    return Path(write_report(out).path)


def _open(driver, path: Path) -> float:
    """Load the page and wait until every figure is drawn in full (data-complete: a large cloud is drawn in two
    steps); returns the page's first-view time (data-ready) in seconds."""
    driver.get_log("browser")  # drop what earlier pages logged
    driver.get(path.as_uri())
    deadline = time.monotonic() + READY_TIMEOUT_S
    while time.monotonic() < deadline:
        done = driver.execute_script("return document.body && document.body.getAttribute('data-complete')")
        if done:
            ready = driver.execute_script("return document.body.getAttribute('data-ready')")
            assert ready is not None and float(ready) <= float(done)
            return float(ready) / 1000.0
        time.sleep(0.1)
    raise AssertionError(f"{path.name}: the figures were not drawn in {READY_TIMEOUT_S} s")


def _pixels(element) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(element.screenshot_as_png)).convert("L"), dtype=np.float64)


@pytest.mark.parametrize("which", ["unity", "temple"])
def test_report_opens_without_errors_and_its_3d_view_turns(browser, which, request):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    path = request.getfixturevalue(f"{which}_report")
    _open(browser, path)
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, errors
    for sid, heading in SECTIONS:
        section = browser.find_element(By.ID, sid)
        assert section.find_element(By.TAG_NAME, "h2").text == heading
    present = {s.get_attribute("id") for s in browser.find_elements(By.CSS_SELECTOR, 'section[data-status="present"]')}
    assert {"summary", "scene", "match-graph", "histograms", "per-image-error", "convergence", "images",
            "failures"} <= present
    # The 2-D figures are plotly plots; the 3-D view is the page's own WebGL canvas.
    assert len(browser.find_elements(By.CSS_SELECTOR, ".js-plotly-plot")) == 5
    assert browser.find_elements(By.CSS_SELECTOR, "#fig-scene canvas")
    scene = browser.find_element(By.ID, "fig-scene")
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'})", scene)
    time.sleep(0.5)
    before = _pixels(scene)
    assert before.std() > 5.0, "the 3-D view is blank"
    ActionChains(browser).move_to_element(scene).click_and_hold().move_by_offset(150, 40).pause(0.2) \
        .move_by_offset(60, 10).release().perform()
    time.sleep(1.0)
    after = _pixels(scene)
    assert before.shape == after.shape
    assert np.mean(np.abs(after - before)) > 0.5, "dragging did not turn the 3-D view"


def test_a_large_cloud_is_drawn_first_in_part_then_whole_and_cameras_are_named(browser, tmp_path):
    """With fewer points drawn first than the model holds, the 3-D view's first frame draws that many (a uniform
    sample), the next every point; pointing at a camera centre shows its name, and unticking a layer hides it."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    from raybundle.io.colmap import read_model
    from raybundle.report import ReportOptions, write_report

    from .conftest import TEMPLE_RUN

    out = tmp_path / "run"
    shutil.copytree(TEMPLE_RUN, out)
    model = read_model(out / "sparse" / "0")
    path = Path(write_report(out, options=ReportOptions(first_points=500)).path)
    _open(browser, path)
    assert not [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    state = browser.execute_script("var s = document.getElementById('fig-scene').rbScene;"
                                   "return {first: s.firstFrame, drawn: s.drawn, names: s.names};")
    assert state["first"]["sparse"] == 500 and state["drawn"]["sparse"] == model.num_points
    assert state["drawn"]["cameras"] == len(model.images) == len(state["names"])
    assert browser.find_elements(By.CSS_SELECTOR, "#fig-scene .rb-colorbar")
    scene = browser.find_element(By.ID, "fig-scene")
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'})", scene)
    time.sleep(0.3)
    # Hover the first camera in view: its name shows.
    canvas = browser.find_element(By.CSS_SELECTOR, "#fig-scene canvas")
    width, height = canvas.size["width"], canvas.size["height"]
    spots = browser.execute_script("var s = document.getElementById('fig-scene').rbScene, out = [];"
                                   "for (var k = 0; k < s.names.length; k++) out.push(s.onScreen(k)); return out;")
    k, (x, y) = next((k, p) for k, p in enumerate(spots) if p and 5 < p[0] < width - 5 and 5 < p[1] < height - 5)
    ActionChains(browser).move_to_element_with_offset(canvas, int(x - width / 2), int(y - height / 2)).perform()
    time.sleep(0.3)
    tip = browser.find_element(By.CSS_SELECTOR, "#fig-scene .rb-tip")
    assert tip.is_displayed() and tip.text == state["names"][k]
    # Untick the sparse points: the view changes and the next frame draws no points layer.
    before = _pixels(scene)
    browser.find_elements(By.CSS_SELECTOR, "#fig-scene .rb-legend input")[0].click()
    time.sleep(0.5)
    assert np.mean(np.abs(_pixels(scene) - before)) > 0.2
