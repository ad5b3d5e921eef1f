"""The web viewer (issue: the live graph viewer): what a browser sees of a moving arm, what the
viewer costs the agents, a big graph's page, and a camera stream on the page.

    python benchmarks/bench_viewer.py            # 20 s per phase
    python benchmarks/bench_viewer.py --quick    # 5 s per phase
    python benchmarks/bench_viewer.py --only arm|khz|big|camera

Everything runs as agent processes on loopback (a keeper seeded with the Kinova table world,
the viewer as ``cortex viewer``), with headless Chromium (Debian's) driven by Playwright.

- arm: this script's replica writes the arm_base -> gripper RT edge at 30 Hz (x = the write's
  sequence number). The page shows the edge's panel beside the graph view; a MutationObserver
  in the page stamps every change of its translation label (``Date.now()``, the same clock as
  the writer's ``time.time()``). Figures: changes shown per second; write to page p50 / p99;
  the viewer process's CPU over the phase (/proc).
- khz: a heartbeat agent writes at 1 kHz; this script's replica measures each write's write to
  visible latency (its writer stamp), in one run: with no viewer, with the viewer's replica up
  and no page, and with a page open on the written node (the browser on the same 2 cores).
- big: a world of 1,000 nodes and 3,000 edges (an RT tree of 999 edges and 2,001 symbolic
  ones) seeds a keeper; the time from the page's navigation to its graph view holding every
  node.
- camera: this script publishes 640x480 RGB-D frames at 30 Hz on the camera node's stream (a
  gradient with sensor noise and three moving squares); the page shows the camera tab, whose
  images are MJPEG streams; the figure is the distinct pictures per second the RGB image shows,
  sampled at every animation frame of the browser.

Writes benchmarks/results/viewer.json.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents._demo_procs import DemoProc, DemoRun, free_port, wait_for
from benchmarks._common import bench_args, cpu_s, report

ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"]


def _wait(seconds: float, page: Any = None) -> None:
    """Sleep; with a page, let Playwright pump its connection meanwhile (a sync Playwright
    that sleeps stops reading the browser's events, and a browser whose pipe is full stalls
    the page)."""
    if page is None:
        time.sleep(seconds)
    else:
        page.wait_for_timeout(seconds * 1000.0)


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(xs, q)) if xs else float("nan")


def _keeper(run: DemoRun, graph: str, world: str) -> None:
    if run.keeper(graph, world) is None:
        raise SystemExit("the keeper did not start:\n" + run.procs[-1].log_tail())


def _viewer(run: DemoRun, graph: str, port: int) -> DemoProc:
    p = run.start("--graph", graph, "--port", str(port), "--id", "9", command=("viewer",))
    if p is None:
        raise SystemExit("the viewer did not start")
    return p


def _page(browser: Any, url: str) -> Any:
    pg = browser.new_context(viewport={"width": 1400, "height": 900}).new_page()
    pg.set_default_timeout(30_000)
    pg.goto(url)
    pg.wait_for_selector(".graph-view canvas")
    return pg


class Latency:
    """Write -> visible latency of one node's attribute at a replica (the writer's stamp)."""

    def __init__(self, g: Any, node: str, attr: str) -> None:
        self.samples: list[float] = []
        self.on = False
        self.nid = g.id_of(node)
        self.attr = attr
        self.sub = g.subscribe(self._ev)

    def _ev(self, ev: Any) -> None:
        if not self.on or ev.node != self.nid:
            return
        now = time.time_ns()
        for name, a in zip(ev.attrs, ev.values, strict=False):
            if name == self.attr:
                self.samples.append((now - a.timestamp) / 1e6)

    def phase(self, seconds: float, page: Any = None) -> list[float]:
        self.samples = []
        self.on = True
        _wait(seconds, page)
        self.on = False
        return list(self.samples)


def _arm(browser: Any, seconds: float) -> list[dict[str, Any]]:
    """The arm at 30 Hz, the page on its edge: what the page shows, and the viewer's CPU."""
    run = DemoRun()
    try:
        _keeper(run, "demo", "kinova_table")
        g = run.observe(5, "demo")
        wait_for(lambda: g.has_node("gripper"), 10)
        port = free_port()
        viewer = _viewer(run, "demo", port)
        writes: dict[int, float] = {}
        stop = threading.Event()

        def arm() -> None:
            seq = 0
            next_t = time.monotonic()
            while not stop.is_set():
                seq += 1
                writes[seq] = time.time() * 1000.0
                g.rt.insert_or_assign("arm_base", "gripper", [float(seq), -20.0, 500.0], [0, 0, 0])
                next_t += 1 / 30
                stop.wait(max(0.0, next_t - time.monotonic()))

        t = threading.Thread(target=arm, daemon=True)
        t.start()
        pg = _page(browser, f"http://127.0.0.1:{port}/")
        pg.get_by_role("tab", name="Tree").click()
        pg.locator(".q-tree__node-header").get_by_text("gripper", exact=True).first.click()
        pg.locator(".edge-button", has_text="arm_base -[RT]-> gripper").click()
        pg.get_by_role("tab", name="Graph").click()  # the graph view flashing beside the panel
        pg.locator("#pose-translation").wait_for()
        pg.evaluate(
            """() => {
                window.seen = [];
                const box = document.querySelector('#panel-pose');
                new MutationObserver(() => {
                    const el = document.querySelector('#pose-translation');
                    if (el) window.seen.push([Date.now(), el.innerText]);
                }).observe(box, {childList: true, characterData: true, subtree: true});
            }"""
        )
        _wait(1.0, pg)
        pg.evaluate("() => { window.seen = []; }")
        cpu0, w0 = cpu_s(viewer.p.pid), time.monotonic()
        _wait(seconds, pg)
        cpu = (cpu_s(viewer.p.pid) - cpu0) / (time.monotonic() - w0)
        seen = pg.evaluate("() => window.seen")
        stop.set()
        t.join()
        shown: list[float] = []
        values = set()
        for ts, text in seen:
            try:
                seq = int(float(text.split(":", 1)[1].split(",")[0]))
            except (IndexError, ValueError):
                continue
            if seq in writes and seq not in values:
                values.add(seq)
                shown.append(ts - writes[seq])
        rate = len(values) / seconds
        return [
            {"figure": "arm at 30 Hz: pose changes shown", "value": round(rate, 1),
             "unit": "Hz", "goal": ">= 20", "ok": rate >= 20},
            {"figure": "arm at 30 Hz: write -> page p50", "value": round(_pct(shown, 50), 1),
             "unit": "ms", "goal": "", "ok": None},
            {"figure": "arm at 30 Hz: write -> page p99", "value": round(_pct(shown, 99), 1),
             "unit": "ms", "goal": "<= 100", "ok": _pct(shown, 99) <= 100},
            {"figure": "viewer process CPU (arm, page open)", "value": round(cpu, 3),
             "unit": "core", "goal": "<= 0.3", "ok": cpu <= 0.3},
        ]  # fmt: skip
    finally:
        run.close()


def _khz(browser: Any, seconds: float) -> list[dict[str, Any]]:
    """A heartbeat agent writing at 1 kHz, seen by this script's replica: its write -> visible
    latency with no viewer, with the viewer's replica up, and with a page open on it."""
    run = DemoRun()
    try:
        _keeper(run, "demo", "kinova_table")
        if run.start(
            "heartbeat", "--id", "3", "--graph", "demo", "--set", "rate_hz=1000",
            "--set", "params.node=hb",
        ) is None:  # fmt: skip
            raise SystemExit("the heartbeat agent did not start")
        g = run.observe(5, "demo")
        wait_for(lambda: g.has_node("hb"), 10)
        lat = Latency(g, "hb", "heartbeat")
        time.sleep(1.0)
        without = lat.phase(seconds)
        port = free_port()
        viewer = _viewer(run, "demo", port)
        time.sleep(1.0)
        cpu0, w0 = cpu_s(viewer.p.pid), time.monotonic()
        idle = lat.phase(seconds)
        cpu_idle = (cpu_s(viewer.p.pid) - cpu0) / (time.monotonic() - w0)
        pg = _page(browser, f"http://127.0.0.1:{port}/")
        pg.get_by_role("tab", name="Tree").click()
        pg.locator(".q-tree__node-header").get_by_text("hb", exact=True).first.click()
        pg.get_by_role("tab", name="Graph").click()
        _wait(1.0, pg)
        cpu0, w0 = cpu_s(viewer.p.pid), time.monotonic()
        with_page = lat.phase(seconds, pg)
        cpu_page = (cpu_s(viewer.p.pid) - cpu0) / (time.monotonic() - w0)
        return [
            {"figure": "1 kHz writes p50: no viewer", "value": round(_pct(without, 50), 3),
             "unit": "ms", "goal": "", "ok": None},
            {"figure": "1 kHz writes p50: viewer, no page", "value": round(_pct(idle, 50), 3),
             "unit": "ms", "goal": "", "ok": None},
            {"figure": "1 kHz writes p50: page open", "value": round(_pct(with_page, 50), 3),
             "unit": "ms", "goal": "", "ok": None},
            {"figure": "1 kHz writes p99: no viewer", "value": round(_pct(without, 99), 3),
             "unit": "ms", "goal": "", "ok": None},
            {"figure": "1 kHz writes p99: viewer, no page", "value": round(_pct(idle, 99), 3),
             "unit": "ms", "goal": "", "ok": None},
            {"figure": "1 kHz writes p99: page open", "value": round(_pct(with_page, 99), 3),
             "unit": "ms", "goal": "", "ok": None},
            {"figure": "1 kHz writes seen: none / no page / page", "unit": "",
             "value": f"{len(without)} / {len(idle)} / {len(with_page)}", "goal": "", "ok": None},
            {"figure": "viewer CPU at 1 kHz: no page / page", "unit": "core",
             "value": f"{cpu_idle:.3f} / {cpu_page:.3f}", "goal": "", "ok": None},
        ]  # fmt: skip
    finally:
        run.close()


def _big_world(path: Path, nodes: int = 1000, edges: int = 3000) -> None:
    rng = np.random.default_rng(7)
    symbols: dict[str, Any] = {}
    for i in range(1, nodes + 1):
        symbols[str(i)] = {
            "id": str(i),
            "name": "root" if i == 1 else f"n{i}",
            "type": "root" if i == 1 else "object",
            "attribute": {"level": {"type": 1, "value": 0}, "parent": {"type": 7, "value": 0}},
            "links": [],
        }
    for i in range(2, nodes + 1):  # an RT tree
        parent = int(rng.integers(1, i))
        symbols[str(parent)]["links"].append(
            {"src": str(parent), "dst": str(i), "label": "RT", "linkAttribute": {
                "rt_translation": {"type": 3, "value": [1.0, 0.0, 0.0]},
                "rt_rotation_euler_xyz": {"type": 3, "value": [0.0, 0.0, 0.0]}}}
        )  # fmt: skip
    pairs: set[tuple[int, int]] = set()
    while len(pairs) < edges - (nodes - 1):
        a, b = (int(x) for x in rng.integers(1, nodes + 1, size=2))
        pairs.add((a, b))
    for a, b in pairs:
        symbols[str(a)]["links"].append(
            {"src": str(a), "dst": str(b), "label": "has", "linkAttribute": {}}
        )
    path.write_text(json.dumps({"DSRModel": {"symbols": symbols}}))


def _big(browser: Any) -> list[dict[str, Any]]:
    run = DemoRun()
    tmp = tempfile.TemporaryDirectory()
    try:
        world = Path(tmp.name) / "big.json"
        _big_world(world)
        _keeper(run, "big", str(world))
        port = free_port()
        _viewer(run, "big", port)
        ctx = browser.new_context(viewport={"width": 1400, "height": 900})
        pg = ctx.new_page()
        pg.set_default_timeout(60_000)
        t0 = time.monotonic()
        pg.goto(f"http://127.0.0.1:{port}/")
        pg.wait_for_function(
            """() => {
                const el = document.querySelector('.graph-view');
                if (!el) return false;
                const c = getElement(el);
                const o = c && c.chart && c.chart.getOption();
                return o && o.series && o.series[0] && o.series[0].data.length >= 1000;
            }"""
        )
        ready = time.monotonic() - t0
        ctx.close()
        return [
            {"figure": "1,000 nodes / 3,000 edges: page ready", "value": round(ready, 2),
             "unit": "s", "goal": "<= 3", "ok": ready <= 3.0},
        ]  # fmt: skip
    finally:
        run.close()
        tmp.cleanup()


def _camera(browser: Any, seconds: float) -> list[dict[str, Any]]:
    from dsr.zenoh.streams import StreamWriter

    run = DemoRun()
    try:
        _keeper(run, "demo", "kinova_table")
        g = run.observe(5, "demo")
        wait_for(lambda: g.has_node("camera"), 10)
        writer = StreamWriter(run.session, g, "camera", "rgbd")
        stop = threading.Event()
        # a camera-like picture: a lit table (a gradient), sensor noise of a few levels, and
        # squares that move every frame (uniform noise would be no camera, and the worst case
        # of JPEG by far)
        rng = np.random.default_rng(3)
        yy, xx = np.mgrid[0:480, 0:640]
        base = np.stack([120 + xx / 8, 100 + yy / 8, 90 + (xx + yy) / 16], axis=-1)
        noise = rng.integers(-3, 4, size=(480, 640, 3))
        rgb = np.clip(base + noise, 0, 255).astype(np.uint8)
        depth = (600 + yy + rng.integers(-2, 3, size=(480, 640))).astype(np.uint16)

        def publish() -> None:
            next_t = time.monotonic()
            i = 0
            while not stop.is_set():
                i += 1
                frame = rgb.copy()
                for k in range(3):
                    x0, y0 = (i * 6 + 150 * k) % 560, 100 + 110 * k
                    frame[y0 : y0 + 60, x0 : x0 + 60] = (230, 230, 230)
                writer.publish({"rgb": frame, "depth": depth})
                next_t += 1 / 30
                stop.wait(max(0.0, next_t - time.monotonic()))

        t = threading.Thread(target=publish, daemon=True)
        t.start()
        wait_for(lambda: g.get_attr("camera", "stream_key", None) is not None, 10)
        port = free_port()
        viewer = _viewer(run, "demo", port)
        pg = _page(browser, f"http://127.0.0.1:{port}/")
        pg.get_by_role("tab", name="Camera").click()
        pg.locator(".camera-select").click()
        pg.get_by_role("option", name="camera").click()
        pg.locator("#camera-rgb img").wait_for()
        # the image is an MJPEG stream: count the distinct pictures it shows, sampled at every
        # animation frame of the browser (drawn small on a canvas, summed)
        pg.evaluate(
            """() => {
                window.loads = 0;
                const canvas = document.createElement('canvas');
                canvas.width = 160; canvas.height = 120;
                const ctx = canvas.getContext('2d', {willReadFrequently: true});
                let last = -1;
                const look = () => {
                    const img = document.querySelector('#camera-rgb img');
                    if (img && img.naturalWidth > 0) {
                        ctx.drawImage(img, 0, 0, 160, 120);
                        const px = ctx.getImageData(0, 0, 160, 120).data;
                        let sum = 0;
                        for (let i = 0; i < px.length; i += 4) sum = (sum * 31 + px[i]) >>> 0;
                        if (sum !== last) { window.loads += 1; last = sum; }
                    }
                    requestAnimationFrame(look);
                };
                requestAnimationFrame(look);
            }"""
        )
        _wait(1.0, pg)
        pg.evaluate("() => { window.loads = 0; }")
        cpu0, w0 = cpu_s(viewer.p.pid), time.monotonic()
        _wait(seconds, pg)
        loads = pg.evaluate("() => window.loads")
        cpu = (cpu_s(viewer.p.pid) - cpu0) / (time.monotonic() - w0)
        stop.set()
        t.join()
        writer.close()
        rate = loads / seconds
        return [
            {"figure": "camera 640x480 at 30 Hz: shown", "value": round(rate, 1),
             "unit": "Hz", "goal": ">= 15", "ok": rate >= 15},
            {"figure": "viewer process CPU (camera shown)", "value": round(cpu, 3),
             "unit": "core", "goal": "", "ok": None},
        ]  # fmt: skip
    finally:
        run.close()


def main() -> None:
    ap = bench_args(__doc__)
    ap.add_argument("--only", choices=["arm", "khz", "big", "camera"])
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    if chromium is None:
        raise SystemExit("needs Debian's chromium (apt-get install chromium)")
    seconds = 5.0 if args.quick else 20.0
    rows: list[dict[str, Any]] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=ARGS)
        try:
            if args.only in (None, "arm"):
                rows += _arm(browser, seconds)
            if args.only in (None, "khz"):
                rows += _khz(browser, seconds)
            if args.only in (None, "big"):
                rows += _big(browser)
            if args.only in (None, "camera"):
                rows += _camera(browser, seconds)
        finally:
            browser.close()
    report("viewer", rows, args.out)


if __name__ == "__main__":
    main()
