"""The HTML report: its size and the time to write it and to open it in a browser, against plotly's own
``write_html`` of the same points.

Runs (each measurement beside the load average, since the machine is shared):
- a synthetic 47-camera reconstruction at 50k, 100k and 200k points (the 47-image set of the issue is not shared:
  this has its camera count and the 200k-point limit), written as a bare sparse/0 model;
- the committed templeSparseRing run (tests/data/report_templeSparseRing, 16 images with thumbnails).
For each: ``raybundle report`` in a fresh process (what a user waits for), the HTML's size, and three times from
navigation start in headless Chromium, the median of three loads: the first paint of the page's content, the
first view (every figure drawn, the 3-D view with its first points: the page's ``data-ready`` mark) and the
whole view (``data-complete``). Each load is of a copy of the file under a new name: a browser compiles a page's
inline scripts faster on a second visit of the same address, and a user opens a new report. The peer is
``plotly.graph_objects.Figure.write_html`` (plotly.js inline) of the same points and frusta as one Scatter3d
figure: the usual way to make such a page.

    python benchmarks/report.py [--quick] [--render-only]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common

NAME = "report"
RESULTS = _common.REPO / "benchmarks" / "results"
TEMPLE_RUN = _common.REPO / "tests" / "data" / "report_templeSparseRing"
TEMPLE_IMAGES = _common.REPO / "tests" / "data" / "middlebury_templeSparseRing"
MAX_MB, MAX_OPEN_S = 15.0, 3.0


def _env() -> dict:
    src = str(_common.REPO / "src")
    return {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}


def synthetic_run(folder: Path, num_points: int) -> None:
    """A bare model of 47 cameras on a ring and ``num_points`` points seen by two cameras each."""
    from raybundle.io.colmap import write_model
    from raybundle.sfm.bundle_problem import reconstruction_from_bundle_problem
    from raybundle.synthetic.bundle import make_problem

    scene = make_problem(num_cameras=47, num_points=num_points, seed=3, min_track=2, max_track=2,
                         camera_model="SIMPLE_RADIAL", shared_intrinsics=True)
    write_model(reconstruction_from_bundle_problem(scene.ground_truth), folder / "sparse" / "0")


def _cli_report(run: Path, html: Path) -> float:
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "raybundle.cli", "report", str(run), "-o", str(html), "--quiet"],
                          env=_env(), capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - start
    if proc.returncode:
        raise SystemExit(f"raybundle report {run} failed: {proc.stderr}")
    return seconds


def plotly_peer(run: Path, html: Path) -> float:
    """plotly's write_html of the same sparse points (in their colours) and camera frusta."""
    import numpy as np
    import plotly.graph_objects as go

    from raybundle.io.colmap import read_model
    from raybundle.report.plots import frusta_segments, frustum_size

    start = time.perf_counter()
    rec = read_model(run / "sparse" / "0")
    pts = np.array([p.xyz for p in rec.points.values()])
    col = np.array([p.color for p in rec.points.values()])
    ids = rec.registered_image_ids()
    poses = [rec.images[i].cam_from_world for i in ids]
    centers = np.array([p.inverse().translation for p in poses])
    seg, _ = frusta_segments([rec.cameras[rec.images[i].camera_id] for i in ids], poses, frustum_size(pts, centers))
    fig = go.Figure([go.Scatter3d(x=pts[:, 0], y=pts[:, 1], z=pts[:, 2], mode="markers",
                                  marker={"size": 1.6, "color": [f"rgb({r},{g},{b})" for r, g, b in col]}),
                     go.Scatter3d(x=seg[:, 0], y=seg[:, 1], z=seg[:, 2], mode="lines")])
    fig.write_html(str(html), include_plotlyjs=True, full_html=True,
                   post_script="document.body.setAttribute('data-ready', String(performance.now()));")
    return time.perf_counter() - start


def _driver():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = shutil.which("chromium") or "chromium"
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1400,1000",
                "--enable-unsafe-swiftshader", "--use-angle=swiftshader"):
        options.add_argument(arg)
    driver = webdriver.Chrome(service=Service(shutil.which("chromedriver") or "chromedriver"), options=options)
    # On a loaded machine a 200k-point page can take minutes to load: wait for it rather than fail.
    driver.set_page_load_timeout(900)
    with contextlib.suppress(AttributeError):
        driver.command_executor._client_config.timeout = 900
    return driver


def open_seconds(driver, html: Path, repeats: int) -> list[dict]:
    """Seconds from navigation start to the first contentful paint ("paint"), to data-ready ("seconds": the first
    view) and to data-complete ("complete"; the first view where the page has no such mark), each load of a copy
    of ``html`` under a new name, with the load average at its end."""
    out = []
    from selenium.common.exceptions import WebDriverException

    for k in range(repeats):
        fresh = html.with_name(f"{html.stem}.visit{k}{html.suffix}")
        shutil.copyfile(html, fresh)
        driver.get("about:blank")
        try:
            driver.get(fresh.as_uri())
        except WebDriverException as exc:  # recorded as not opened, with the load
            print(f"{html.name}: {type(exc).__name__}", flush=True)
            out.append({"seconds": None, "complete": None, "paint": None, "load": os.getloadavg()[0]})
            continue
        deadline = time.monotonic() + 900
        marks = {}
        while time.monotonic() < deadline:
            marks = driver.execute_script(
                "var b = document.body; if (!b) return {};"
                "var p = performance.getEntriesByName('first-contentful-paint');"
                "return {ready: b.getAttribute('data-ready'), complete: b.getAttribute('data-complete'),"
                " paint: p.length ? p[0].startTime : null, staged: !!document.getElementById('rb-figures'),"
                " scene: (document.getElementById('fig-scene') || b).getAttribute('data-scene-first')};")
            if marks.get("complete") or (marks.get("ready") and not marks.get("staged")):
                break
            time.sleep(0.05)
        ready = marks.get("ready")
        complete = marks.get("complete") or ready
        out.append({"seconds": float(ready) / 1000 if ready else None,
                    "complete": float(complete) / 1000 if complete else None,
                    "scene": float(marks["scene"]) / 1000 if marks.get("scene") else None,
                    "paint": marks["paint"] / 1000 if marks.get("paint") else None, "load": os.getloadavg()[0]})
        fresh.unlink(missing_ok=True)
    return out


def measure(quick: bool) -> dict:
    # --quick: the 200k case alone (and the temple run), one load each: what a loaded machine can afford.
    sizes = [200_000] if quick else [50_000, 100_000, 200_000]
    repeats = 1 if quick else 3
    rows = []
    work = Path(tempfile.mkdtemp(prefix="rb_report_bench_"))
    driver = _driver()
    try:
        cases = []
        temple = work / "temple"
        shutil.copytree(TEMPLE_RUN, temple)
        text = (temple / "report.json").read_text().replace('"../middlebury_templeSparseRing"',
                                                            json.dumps(str(TEMPLE_IMAGES)))
        (temple / "report.json").write_text(text)
        cases.append(("templeSparseRing run (16 images, thumbnails)", temple))
        for n in sizes:
            folder = work / f"synthetic_{n}"
            load = os.getloadavg()[0]
            start = time.perf_counter()
            synthetic_run(folder, n)
            print(f"synthetic {n}: built in {time.perf_counter() - start:.0f} s (load {load:.1f})", flush=True)
            cases.append((f"synthetic 47 cameras, {n:,} points", folder))
        for label, folder in cases:
            html = work / f"{folder.name}.html"
            load = os.getloadavg()[0]
            seconds = _cli_report(folder, html)
            opened = open_seconds(driver, html, repeats)
            peer_html = work / f"{folder.name}_plotly.html"
            peer_seconds = plotly_peer(folder, peer_html)
            peer_open = open_seconds(driver, peer_html, repeats)
            row = {"case": label, "generate_seconds": seconds, "load_generate": load,
                   "size_mb": html.stat().st_size / 1e6, "open": opened,
                   "peer_generate_seconds": peer_seconds, "peer_size_mb": peer_html.stat().st_size / 1e6,
                   "peer_open": peer_open}
            rows.append(row)
            print(json.dumps(row), flush=True)
    finally:
        driver.quit()
        shutil.rmtree(work, ignore_errors=True)
    return {"environment": _common.base_environment(["numpy", "plotly", "selenium"]), "rows": rows,
            "quick": quick}


def _median(samples: list[dict], key: str = "seconds") -> float | None:
    values = [s.get(key) for s in samples if s.get(key) is not None]
    return statistics.median(values) if values else None


def render(report: dict) -> str:
    env = report["environment"]
    rows = report["rows"]
    lines = ["# HTML report: size, generation and opening time", "",
             _common.machine_line(env), f"- **Versions**: {json.dumps(env['versions'])}",
             f"- **Commit**: {env['git_commit']}{' (dirty)' if env['git_dirty'] else ''}; {env['date']}", "",
             "raybundle: `raybundle report RUN -o report.html` in a fresh process (wall time, start-up included). "
             "Peer: plotly's `Figure.write_html` of the same points and frusta (in-process, so without the "
             "start-up). Open: headless Chromium (SwiftShader WebGL, no GPU), a first visit of each file, from "
             "navigation start to the first paint of the content, to the 3-D view's first frame (its own WebGL, "
             "drawn before plotly.js is parsed; a cloud above 10k points with 10k of them), to the first view "
             "(every figure drawn: the 2-D plotly figures too) and to the whole view (every point), median of "
             "the loads; each with the 1-minute load average (2 cores: above 2, every timing is stretched).", "",
             "| case | raybundle: generate (s) | size (MB) | content shown (s) | 3-D view drawn (s) | "
             "first view (s) | whole view (s) | load | plotly write_html: generate (s) | size (MB) | "
             "content shown (s) | drawn (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        load = max([r["load_generate"], *[s["load"] for s in r["open"]]])
        lines.append(f"| {r['case']} | {_common.fmt(r['generate_seconds'], '.2f')} | {r['size_mb']:.1f} | "
                     f"{_common.fmt(_median(r['open'], 'paint'), '.2f')} | "
                     f"{_common.fmt(_median(r['open'], 'scene'), '.2f')} | "
                     f"{_common.fmt(_median(r['open']), '.2f')} | "
                     f"{_common.fmt(_median(r['open'], 'complete'), '.2f')} | {load:.1f} | "
                     f"{_common.fmt(r['peer_generate_seconds'], '.2f')} | {r['peer_size_mb']:.1f} | "
                     f"{_common.fmt(_median(r['peer_open'], 'paint'), '.2f')} | "
                     f"{_common.fmt(_median(r['peer_open']), '.2f')} |")
    targets = _common.Targets()
    big = next((r for r in rows if "200,000" in r["case"]), None)
    if big:
        targets.add(f"file ≤ {MAX_MB:g} MB at 200k points", big["size_mb"] <= MAX_MB,
                    f"{big['size_mb']:.1f} MB (plotly write_html: {big['peer_size_mb']:.1f} MB)")
        med, whole = _median(big["open"]), _median(big["open"], "complete")
        paint = _median(big["open"], "paint")
        loads = ", ".join(f"{s['load']:.1f}" for s in big["open"])
        scene = _median(big["open"], "scene")
        targets.add(f"opens in the browser in ≤ {MAX_OPEN_S:g} s (200k points): every figure drawn",
                    None if med is None else med <= MAX_OPEN_S,
                    f"first view {_common.fmt(med, '.2f')} s (the 3-D view at {_common.fmt(scene, '.2f')} s), every "
                    f"point {_common.fmt(whole, '.2f')} s, the content {_common.fmt(paint, '.2f')} s, at load "
                    f"{loads} (plotly write_html: "
                    f"{_common.fmt(_median(big['peer_open']), '.2f')} s)")
    lines += ["", *_common.targets_table(targets, 300), ""]
    growth = [r for r in rows if r["case"].startswith("synthetic")]
    notes = []
    if len(growth) >= 2:
        a, b = growth[0], growth[-1]
        per_point = (b["size_mb"] - a["size_mb"]) / max(int(b["case"].split(", ")[1].split()[0].replace(",", ""))
                                                          - int(a["case"].split(", ")[1].split()[0].replace(",", "")),
                                                          1)
        notes.append(f"Size grows linearly with the points drawn: {1e6 * per_point:.1f} bytes a point (float32 "
                     "positions and RGB bytes, base64) on top of plotly.js (4.8 MB); plotly's own "
                     "write_html writes the colours as strings and the positions as float64.")
        notes.append("Generation grows linearly too (reading the model and the per-image statistics dominate); "
                     "opening grows with the WebGL upload of the points, in software here.")
    notes.append("Cost per point drawn: three float32 coordinates and three colour bytes, base64-encoded: 20 bytes, "
                 "so 200k points add 4.0 MB to the 4.8 MB of plotly.js and the page's few hundred kB (thumbnails "
                 "are ~5 kB an image).")
    notes.append("Why the 3-D view is not plotly's: Chrome's profiler showed plotly.js drawing each 3-D marker as "
                 "the triangles of its glyph (19 for a circle: 11.4 million vertices a frame at 200k points in "
                 "software WebGL), and its scene taking 1.3-3 s to set up its WebGL programs before any point; with "
                 "the 4.8 MB of plotly.js to compile first, the first view took 6.3 s at 200k points. The page's own "
                 "renderer (raybundle/report/scene3d.js, WebGL 1) draws a point as one vertex and runs before "
                 "plotly.js is parsed, so the 3-D view no longer waits for that library at all.")
    notes.append("The floor under the first view is now plotly.js itself, which the 2-D figures need: a first visit "
                 "compiles its 4.8 MB (about 2 s here; a second visit of the same address about 0.3 s). A browser "
                 "with a GPU was not measured.")
    notes.append("The 3-D view is capped at 200k points (a seeded uniform sample, stated on the page), so the file "
                 "stays under the limit whatever the model's size.")
    lines += _common.notes_list(notes, 400)
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="200k points only, and one load each")
    parser.add_argument("--render-only", action="store_true", help="rewrite the .md from the .json")
    args = parser.parse_args()
    if args.render_only:
        return _common.render_only(RESULTS, NAME, render)
    report = measure(args.quick)
    _, md = _common.write_report(RESULTS, NAME, report, render)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
