"""The web viewer (issue: the live graph viewer): what a browser sees of a moving arm, what the
viewer costs the agents, a big graph's page, and a camera stream on the page.

    python benchmarks/bench_viewer.py            # 20 s per phase
    python benchmarks/bench_viewer.py --quick    # 5 s per phase
    python benchmarks/bench_viewer.py --only arm|big|camera

Everything runs as agent processes on loopback (a keeper seeded with the Kinova table world,
the viewer as ``cortex viewer``), with headless Chromium (Debian's) driven by Playwright.

- arm: this script's replica writes the arm_base -> gripper RT edge at 30 Hz (x = the write's
  sequence number) while a heartbeat agent writes at 1 kHz. The page shows the edge's panel; a
  MutationObserver in the page stamps every change of its translation label (``Date.now()``,
  the same clock as the writer's ``time.time()``). Figures: changes shown per second; write to
  page p50 / p99; the viewer process's CPU over the phase (/proc); the 1 kHz writes' write to
  visible latency at this script's replica, in the same run, before the viewer starts and
  while it serves the page.
- big: a world of 1,000 nodes and 3,000 edges (an RT tree of 999 edges and 2,001 symbolic
  ones) seeds a keeper; the time from the page's navigation to its graph view holding every
  node.
- camera: this script publishes 640x480 RGB-D frames at 30 Hz on the camera node's stream; the
  page shows the camera tab; the figure is the RGB image's loads per second in the page.

Writes benchmarks/results/viewer.json.
"""

from __future__ import annotations

import json
import os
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
from benchmarks._common import bench_args, report

ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"]
TICKS = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        parts = f.read().rsplit(")", 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / TICKS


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
    p = run.start(
        "idle", "--id", "1", "--graph", graph, "--set", "join_timeout=0.5",
        "--set", f"seed_world={world}",
    )  # fmt: skip
    if p is None:
        raise SystemExit("the keeper did not start")


def _viewer(run: DemoRun, graph: str, port: int) -> DemoProc:
    p = run.start("--graph", graph, "--port", str(port), "--id", "9", command=("viewer",))
    if p is None:
        raise SystemExit("the viewer did not start")
    return p


def _page(browser: Any, url: str) -> Any:
    pg = browser.new_context(viewport={"width": 1400, "height": 900}).new_page()
    pg.set_default_timeout(30_000)
    pg.on("framenavigated", lambda f: print("NAV", time.monotonic(), f.url, file=sys.stderr))
    pg.on(
        "console",
        lambda m: (
            print("CONSOLE", m.text[:200], file=sys.stderr) if "Anchor" not in m.text else None
        ),
    )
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
    run = DemoRun()
    try:
        _keeper(run, "demo", "kinova_table")
        if run.start(
            "heartbeat", "--id", "3", "--graph", "demo", "--set", "rate_hz=1000",
            "--set", "params.node=hb",
        ) is None:  # fmt: skip
            raise SystemExit("the heartbeat agent did not start")
        g = run.observe(5, "demo")
        wait_for(lambda: g.has_node("hb") and g.has_node("gripper"), 10)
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
        lat = Latency(g, "hb", "heartbeat")
        time.sleep(1.0)
        without = lat.phase(seconds)
        port = free_port()
        viewer = _viewer(run, "demo", port)
        time.sleep(1.0)
        idle = lat.phase(seconds)  # the viewer's replica up, no page open
        pg = _page(browser, f"http://127.0.0.1:{port}/")
        pg.get_by_role("tab", name="Tree").click()
        pg.locator(".q-tree__node-header").get_by_text("gripper", exact=True).first.click()
        pg.locator(".edge-button", has_text="arm_base -[RT]-> gripper").click()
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
        cpu0, w0 = _cpu_s(viewer.p.pid), time.monotonic()
        with_viewer = lat.phase(seconds, pg)
        cpu = (_cpu_s(viewer.p.pid) - cpu0) / (time.monotonic() - w0)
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
            {"figure": "viewer process CPU (page open)", "value": round(cpu, 3),
             "unit": "core", "goal": "<= 0.3", "ok": cpu <= 0.3},
            {"figure": "1 kHz writes p50, no viewer", "value": round(_pct(without, 50), 3),
             "unit": "ms", "goal": "", "ok": None},
            {"figure": "1 kHz writes p50, viewer, no page", "value": round(_pct(idle, 50), 3),
             "unit": "ms", "goal": "", "ok": None},
            {"figure": "1 kHz writes p50, viewer serving", "value": round(_pct(with_viewer, 50), 3),
             "unit": "ms", "goal": "", "ok": None},
            {"figure": "1 kHz writes p99, no viewer", "value": round(_pct(without, 99), 3),
             "unit": "ms", "goal": "", "ok": None},
            {"figure": "1 kHz writes p99, viewer, no page", "value": round(_pct(idle, 99), 3),
             "unit": "ms", "goal": "", "ok": None},
            {"figure": "1 kHz writes p99, viewer serving", "value": round(_pct(with_viewer, 99), 3),
             "unit": "ms", "goal": "", "ok": None},
            {"figure": "1 kHz writes seen: none / no page / page", "unit": "",
             "value": f"{len(without)} / {len(idle)} / {len(with_viewer)}", "goal": "",
             "ok": None},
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
                "rt_translation": {"type": 11, "value": [1.0, 0.0, 0.0]},
                "rt_rotation_euler_xyz": {"type": 11, "value": [0.0, 0.0, 0.0]}}}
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
        rng = np.random.default_rng(3)
        rgb = rng.integers(0, 255, size=(480, 640, 3), dtype=np.uint8)
        depth = rng.integers(300, 2000, size=(480, 640), dtype=np.uint16)

        def publish() -> None:
            next_t = time.monotonic()
            i = 0
            while not stop.is_set():
                i += 1
                rgb[:, (i * 8) % 640] = 255  # a moving line: each frame differs
                writer.publish({"rgb": rgb, "depth": depth})
                next_t += 1 / 30
                stop.wait(max(0.0, next_t - time.monotonic()))

        t = threading.Thread(target=publish, daemon=True)
        t.start()
        wait_for(lambda: g.get_attr("camera", "stream_key", None) is not None, 10)
        port = free_port()
        viewer = _viewer(run, "demo", port)
        pg = _page(browser, f"http://127.0.0.1:{port}/")
        pg.get_by_role("tab", name="Camera").click()
        pg.locator(".q-select").first.click()
        pg.get_by_role("option", name="camera").click()
        pg.locator("#camera-rgb img").wait_for()
        pg.evaluate(
            """() => {
                window.loads = 0;
                document.querySelector('#camera-rgb img')
                    .addEventListener('load', () => { window.loads += 1; });
            }"""
        )
        _wait(1.0, pg)
        pg.evaluate("() => { window.loads = 0; }")
        cpu0, w0 = _cpu_s(viewer.p.pid), time.monotonic()
        _wait(seconds, pg)
        loads = pg.evaluate("() => window.loads")
        cpu = (_cpu_s(viewer.p.pid) - cpu0) / (time.monotonic() - w0)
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
    ap.add_argument("--only", choices=["arm", "big", "camera"])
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
            if args.only in (None, "big"):
                rows += _big(browser)
            if args.only in (None, "camera"):
                rows += _camera(browser, seconds)
        finally:
            browser.close()
    report("viewer", rows, args.out)


if __name__ == "__main__":
    main()
