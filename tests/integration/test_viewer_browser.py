"""The viewer in a real browser: headless Chromium (Debian's package) driven by Playwright.

Agent processes on loopback: a keeper seeded with the Kinova table world, a viewer (and a
read-only one), and writes from other processes (`cortex graph set`, this test's own replica).
Set ``VIEWER_SCREENSHOTS=DIR`` to keep the page's screenshots (the README's come from there).
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents._demo_procs import DemoProc, DemoRun, free_port, wait_for
from dsr import Graph
from dsr.recording import Recording

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = shutil.which("chromium")
ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"]
WAIT_MS = 15_000

if importlib.util.find_spec("playwright") is None or CHROMIUM is None:
    if os.environ.get("CI"):
        raise RuntimeError("the viewer's browser tests need playwright and Debian's chromium")
    pytest.skip("needs playwright and a chromium executable", allow_module_level=True)

from playwright.sync_api import Page, sync_playwright  # noqa: E402 - only once it is there


def _url_ok(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=2) as r:
            return bool(r.status == 200)
    except OSError:
        return False


class Cell:
    """The agent processes of these tests, and this test's own replica of their graph."""

    def __init__(self) -> None:
        self.run = DemoRun()
        self.viewer_port = free_port()
        self.ro_port = free_port()
        self.viewer: DemoProc | None = None

    def start(self) -> None:
        keeper = self.run.keeper("demo")
        assert keeper is not None, "the keeper never became ready"
        self.viewer = self.run.start(
            "--graph", "demo", "--port", str(self.viewer_port), "--id", "77", command=("viewer",)
        )
        assert self.viewer is not None, "the viewer never became ready"
        ro = self.run.start(
            "--graph",
            "demo",
            "--port",
            str(self.ro_port),
            "--id",
            "78",
            "--read-only",
            command=("viewer",),
        )
        assert ro is not None, "the read-only viewer never became ready"
        self.g = self.run.observe(5, "demo")
        assert wait_for(lambda: self.g.has_node("camera"), 10)
        assert wait_for(lambda: _url_ok(self.url), 20)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.viewer_port}/"

    @property
    def ro_url(self) -> str:
        return f"http://127.0.0.1:{self.ro_port}/"

    def cli(self, *args: str) -> None:
        env = {**os.environ, "CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{self.run.port}"}
        subprocess.run(
            [sys.executable, "-m", "agents.cli", *args, "--graph", "demo"],
            cwd=ROOT,
            env=env,
            check=True,
            timeout=60,
            stdin=subprocess.DEVNULL,
            capture_output=True,
        )


@pytest.fixture(scope="module")
def cell() -> Iterator[Cell]:
    c = Cell()
    try:
        c.start()
        yield c
    finally:
        c.run.close()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser: Any, cell: Cell) -> Iterator[Page]:
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    pg = ctx.new_page()
    pg.set_default_timeout(WAIT_MS)
    pg.goto(cell.url)
    pg.wait_for_selector(".graph-view canvas")
    try:
        yield pg
    finally:
        ctx.close()


def _shot(pg: Page, name: str, **kw: Any) -> bytes:
    data: bytes = pg.screenshot(**kw)
    out = os.environ.get("VIEWER_SCREENSHOTS")
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / f"viewer-{name}.png").write_bytes(data)
    return data


def _chart_names(pg: Page) -> list[str]:
    return list(
        pg.evaluate(
            """() => {
                const el = document.querySelector('.graph-view');
                const chart = getElement(el).chart;
                return chart.getOption().series[0].data.map(d => d.name);
            }"""
        )
    )


def _select(pg: Page, name: str) -> None:
    pg.get_by_role("tab", name="Tree").click()
    pg.locator(".q-tree__node-header").get_by_text(name, exact=True).first.click()
    pg.wait_for_function(
        "name => document.querySelector('#panel-title').innerText === name", arg=name
    )


def _edit_cell(pg: Page, attr: str, text: str) -> None:
    cell = pg.locator(f'.ag-row[row-id="{attr}"] [col-id="value"]')
    cell.dblclick()
    box = pg.locator(".ag-cell-inline-editing input")
    box.fill(text)
    box.press("Enter")


def _notification(pg: Page, text: str) -> str:
    note = pg.locator(".q-notification", has_text=text).first
    note.wait_for()
    return str(note.inner_text())


def test_the_page_loads_the_world_and_shows_every_node(page: Page, cell: Cell) -> None:
    want = {n.name for n in cell.g.nodes()}
    page.wait_for_function(
        """want => {
            const el = document.querySelector('.graph-view');
            const names = getElement(el).chart.getOption().series[0].data
                .map(d => d.name);
            return want.every(n => names.includes(n));
        }""",
        arg=sorted(want),
    )
    assert want <= set(_chart_names(page))
    assert {"root", "table", "kinova_gen3", "arm_base", "gripper", "camera", "mind"} <= want
    # one light per agent: the keeper and both viewers, alive
    page.locator("#agent-1").wait_for()
    page.locator("#agent-77").wait_for()
    _shot(page, "graph")


def test_a_write_by_another_process_appears_within_one_second(page: Page, cell: Cell) -> None:
    _select(page, "camera")
    cell.cli("graph", "set", "camera", "cam_rgb_focalx", "633")
    assert wait_for(lambda: cell.g.get_attr("camera", "cam_rgb_focalx") == 633, 10)
    t0 = time.monotonic()
    page.locator('.ag-row[row-id="cam_rgb_focalx"] [col-id="value"]', has_text="633").wait_for(
        timeout=1000
    )
    assert time.monotonic() - t0 < 1.0


def test_an_rt_edge_shows_its_pose_live_to_the_parent_or_to_root(page: Page, cell: Cell) -> None:
    _select(page, "gripper")
    page.locator(".edge-button", has_text="arm_base -[RT]-> gripper").click()
    page.wait_for_function(
        "() => document.querySelector('#panel-title').innerText.includes('-[RT]->')"
    )
    cell.g.rt.insert_or_assign("arm_base", "gripper", [123.0, -20.0, 500.0], [0.0, 0.0, 0.0])
    page.locator("#pose-translation", has_text="123.0, -20.0, 500.0").wait_for()
    cell.g.rt.insert_or_assign("kinova_gen3", "arm_base", [10.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    page.locator("#relative-root").click()
    page.locator("#panel-pose", has_text="relative to root").wait_for()
    want = cell.g.rt.world_pose("gripper")[:3, 3]  # the arm base moved: the root sees it
    assert want[0] == pytest.approx(133.0)
    page.locator("#pose-translation", has_text="133.0, -20.0, 500.0").wait_for()


def test_an_edit_in_the_table_reaches_another_replica_with_the_viewers_id(
    page: Page, cell: Cell
) -> None:
    _select(page, "camera")
    _edit_cell(page, "cam_rgb_focaly", "640")
    assert wait_for(lambda: cell.g.get_attr("camera", "cam_rgb_focaly") == 640, 10)
    a = cell.g.get_node("camera").attrs["cam_rgb_focaly"]
    assert a.agent_id == 77
    assert isinstance(a.value, int)  # the attribute's own type, not the text


def test_bad_input_is_refused_with_a_message_and_nothing_is_written(page: Page, cell: Cell) -> None:
    before = cell.g.get_node("table").attrs["width"]
    _select(page, "table")
    _edit_cell(page, "width", "wide")
    assert "not" in _notification(page, "wide")
    page.get_by_text("Add a node").click()
    page.get_by_label("name", exact=True).fill("table")
    page.locator("#insert-node").click()
    assert "exists already" in _notification(page, "exists already")
    assert cell.g.get_node("table").attrs["width"] == before
    assert len(cell.g.nodes("table")) == 1


def test_deleting_a_node_in_the_page_removes_it_everywhere(page: Page, cell: Cell) -> None:
    cell.g.insert_node("object", "victim")
    cell.g.rt.insert_or_assign("root", "victim", [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    page.get_by_role("tab", name="Tree").click()
    page.locator(".q-tree__node-header").get_by_text("victim", exact=True).first.wait_for()
    _select(page, "victim")
    page.locator("#delete-node").click()
    page.locator("#confirm-delete").click()
    assert wait_for(lambda: not cell.g.has_node("victim"), 10)
    env = {**os.environ, "CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{cell.run.port}"}
    shown = subprocess.run(
        [sys.executable, "-m", "agents.cli", "graph", "show", "--json", "--graph", "demo"],
        cwd=ROOT,
        env=env,
        check=True,
        timeout=60,
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
    )
    names = {s["name"] for s in json.loads(shown.stdout)["DSRModel"]["symbols"].values()}
    assert "victim" not in names and "camera" in names


def test_the_3d_pane_renders_the_table(page: Page, cell: Cell) -> None:
    page.get_by_role("tab", name="3D").click()
    scene = page.locator(".scene-view canvas").first
    scene.wait_for()
    # the scene's objects exist once the page has drawn them
    page.wait_for_function(
        """() => {
            const el = document.querySelector('.scene-view');
            const s = getElement(el);
            return s && s.objects && s.objects.size > 5;
        }"""
    )
    time.sleep(0.5)  # the WebGL frame after the objects arrive has no event to await
    png = _shot(page, "3d", clip=scene.bounding_box())
    from io import BytesIO

    from PIL import Image

    img = np.asarray(Image.open(BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    brown = (r > 90) & (r > g + 40) & (r > b + 40)  # the table's colour, lit or in shade
    assert brown.mean() > 0.01, f"only {brown.mean():.4f} of the pane is the table's colour"


def test_the_read_only_viewer_refuses_an_edit_with_a_message(browser: Any, cell: Cell) -> None:
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    try:
        pg = ctx.new_page()
        pg.set_default_timeout(WAIT_MS)
        pg.goto(cell.ro_url)
        pg.locator("#read-only").wait_for()
        before = cell.g.get_node("table").attrs["height"]
        _select(pg, "table")
        _edit_cell(pg, "height", "25")
        assert "read-only" in _notification(pg, "read-only")
        time.sleep(0.3)  # nothing to await - proving that no write arrives
        assert cell.g.get_node("table").attrs["height"] == before
    finally:
        ctx.close()


def test_the_demo_with_the_viewer_prints_its_url_and_serves_the_live_graph(browser: Any) -> None:
    port = free_port()
    p = subprocess.Popen(
        [sys.executable, "-m", "agents.cli", "demo", "--part", "live", "--viewer"]
        + ["--viewer-port", str(port), "--hold", "120"],
        cwd=ROOT,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )
    assert p.stdout is not None
    lines: list[str] = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = p.stdout.readline()
            if not line:
                break
            lines.append(line)
            if "stay up" in line:
                break
        text = "".join(lines)
        assert f"http://127.0.0.1:{port}/" in text, text
        assert "stay up" in text, text
        ctx = browser.new_context(viewport={"width": 1400, "height": 900})
        try:
            pg = ctx.new_page()
            pg.set_default_timeout(WAIT_MS)
            pg.goto(f"http://127.0.0.1:{port}/")
            pg.wait_for_function(
                """() => {
                    const el = document.querySelector('.graph-view');
                    const names = getElement(el).chart.getOption().series[0].data
                        .map(d => d.name);
                    return ['cube_0', 'cube_1', 'cube_2'].every(n => names.includes(n));
                }"""
            )
            pg.locator("#agent-4").wait_for()  # the arm controller's light
            _shot(pg, "demo")
        finally:
            ctx.close()
        os.killpg(p.pid, signal.SIGINT)  # Ctrl-C in the demo's terminal
        assert p.wait(timeout=60) == 0
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)
        p.stdout.close()


def test_a_camera_stream_is_shown_live(browser: Any, cell: Cell) -> None:
    from dsr.zenoh.streams import StreamWriter

    writer = StreamWriter(cell.run.session, cell.g, "camera", "rgbd")
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[100:200, 100:300] = (200, 40, 40)
    depth = np.full((480, 640), 800, np.uint16)
    try:
        for _ in range(3):
            writer.publish({"rgb": rgb, "depth": depth})
        # the viewer lists the cameras its page finds at load: once the stream key is there
        assert wait_for(lambda: cell.g.get_attr("camera", "stream_key", None) is not None, 10)
        ctx = browser.new_context(viewport={"width": 1400, "height": 900})
        try:
            pg = ctx.new_page()
            pg.set_default_timeout(WAIT_MS)
            pg.goto(cell.url)
            pg.get_by_role("tab", name="Camera").click()
            pg.locator(".camera-select").click()
            pg.get_by_role("option", name="camera").click()
            for _ in range(10):  # frames keep coming while the page looks
                writer.publish({"rgb": rgb, "depth": depth})
                pg.wait_for_timeout(50)
            for box in ("#camera-rgb img", "#camera-depth img"):
                pg.wait_for_function(
                    "sel => { const i = document.querySelector(sel);"
                    " return i && i.naturalWidth === 640 && i.naturalHeight === 480; }",
                    arg=box,
                )
            pg.locator("#camera-info", has_text="frame").wait_for()
            _shot(pg, "camera")
        finally:
            ctx.close()
    finally:
        writer.close()


def test_dragging_a_node_stores_its_place_in_the_graph(page: Page, cell: Cell) -> None:
    # a stored layout for every node: the view draws it as it is (no force layout moving the
    # nodes while the mouse looks for one)
    for i, n in enumerate(cell.g.nodes()):
        cell.g.update_node(n.id, {"pos_x": float(60 * (i % 5)), "pos_y": float(50 * (i // 5))})
    page.wait_for_function(
        "() => getElement(document.querySelector('.graph-view')).chart.getOption()"
        ".series[0].layout === 'none'"
    )
    before = cell.g.get_attr("table", "pos_x")
    page.wait_for_function(
        "() => getElement(document.querySelector('.graph-view')).chart.getOption()"
        ".series[0].data.some(d => d.name === 'table')"
    )
    # where the table is drawn, in the page's pixels
    x, y = page.evaluate(
        """() => {
            const el = document.querySelector('.graph-view');
            const chart = getElement(el).chart;
            const data = chart.getModel().getSeriesByIndex(0).getData();
            let idx = -1;
            for (let i = 0; i < data.count(); i++) if (data.getName(i) === 'table') idx = i;
            const layout = data.getItemLayout(idx);
            const px = chart.convertToPixel({seriesIndex: 0}, layout);
            const box = el.getBoundingClientRect();
            return [box.left + px[0], box.top + px[1]];
        }"""
    )
    page.mouse.move(x, y)
    page.mouse.down()
    for i in range(1, 11):
        page.mouse.move(x + 6 * i, y + 4 * i)
    page.mouse.up()
    assert wait_for(lambda: cell.g.get_attr("table", "pos_x") != before, 10)
    a = cell.g.get_node("table").attrs["pos_x"]
    assert a.agent_id == 77 and math.isfinite(a.value)
    assert math.isfinite(cell.g.get_attr("table", "pos_y"))


def test_save_world_downloads_the_graph_as_a_cortex_world(page: Page, cell: Cell) -> None:
    with page.expect_download() as dl:
        page.get_by_role("button", name="Save world").click()
    path = dl.value.path()
    doc = json.loads(Path(path).read_text())
    names = {s["name"] for s in doc["DSRModel"]["symbols"].values()}
    assert {"root", "table", "camera"} <= names
    from dsr.world import load_world

    g = Graph(8)
    load_world(g, path, register_types=True)  # it loads back as a world file
    assert g.has_node("gripper") and g.rt.parent_of("gripper") == g.id_of("arm_base")


def test_an_agent_that_goes_turns_its_light_off(page: Page, cell: Cell) -> None:
    hb = cell.run.start("heartbeat", "--id", "31", "--graph", "demo", "--set", "rate_hz=20")
    assert hb is not None
    light = page.locator("#agent-31")
    light.wait_for()
    page.wait_for_function(
        "() => document.querySelector('#agent-31').innerText.includes('/s')"
        " && !document.querySelector('#agent-31').innerText.includes('gone')"
    )
    hb.stop()
    page.locator("#agent-31", has_text="gone").wait_for()


def _dominant(url: str) -> int:
    """The colour channel (0 red, 1 green, 2 blue) that dominates the JPEG at ``url``."""
    import io

    from PIL import Image

    with urllib.request.urlopen(url, timeout=5) as r:
        img = np.asarray(Image.open(io.BytesIO(r.read())).convert("RGB"), dtype=float)
    return int(np.argmax(img.reshape(-1, 3).mean(axis=0)))


def _a_recording(path: Path) -> None:
    """A recording on a fake clock: the Kinova table world, a cube that moves for 2 s, and
    ``cube_late``, which only comes at 1.5 s."""
    from dsr import Hub
    from dsr.recording import Recorder
    from dsr.testing import FakeClock
    from dsr.world import load_world, packaged_worlds

    clock = FakeClock(start=1_700_000_000_000_000_000, step=0)  # (stepped by hand)
    hub = Hub(seed=1)
    w = Graph(1, transport=hub.transport(), clock=clock)
    rec = Recorder(path, "lab", clock=clock)
    r = Graph(2, transport=rec.tap(hub.transport()), clock=clock)
    load_world(w, packaged_worlds()["kinova_table"])
    w.insert_node("cube", "cube_0")
    w.rt.insert_or_assign("table", "cube_0", [0.0, 0.0, 25.0], [0.0, 0.0, 0.0])
    w.update_node("camera", {"stream_key": "cortex/lab/stream/camera/rgbd"})
    hub.run_until_quiet()
    rec.keyframe(r.snapshot())
    depth = np.full((48, 64), 600, dtype=np.uint16)
    for i in range(1, 41):
        clock.t += 50_000_000
        w.rt.insert_or_assign("table", "cube_0", [10.0 * i, 0.0, 25.0], [0.0, 0.0, 0.0])
        if i == 30:
            w.insert_node("cube", "cube_late")
        hub.run_until_quiet()
        if i % 5 == 0:  # (the camera at 4 Hz: red for the first second, then green)
            rgb = np.zeros((48, 64, 3), dtype=np.uint8)
            rgb[..., 0 if i <= 20 else 1] = 255
            rec.frame("camera", {"rgb": rgb, "depth": depth}, clock.t)
    rec.keyframe(r.snapshot())
    rec.close()
    r.close()
    w.close()


def test_a_recording_is_scrubbed_with_the_time_slider(browser: Any, tmp_path: Path) -> None:
    path = tmp_path / "lab.mcap"
    _a_recording(path)
    port = free_port()
    p = DemoProc(port, "--file", str(path), "--port", str(port), command=("viewer",))
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    try:
        url = f"http://127.0.0.1:{port}/"
        assert wait_for(lambda: _url_ok(url), 30), p.log_tail()
        pg = ctx.new_page()
        pg.set_default_timeout(WAIT_MS)
        pg.goto(url)
        pg.wait_for_selector(".graph-view canvas")
        pg.locator("#read-only").wait_for()

        def names_have(name: str, present: bool) -> None:
            pg.get_by_role("tab", name="Graph").click()
            pg.wait_for_function(
                """([name, present]) => {
                    const el = document.querySelector('.graph-view');
                    const view = el && getElement(el);  // (being drawn again: the tab came back)
                    if (!view || !view.chart) return false;
                    const d = view.chart.getOption().series[0].data;
                    return d.some(x => x.name === name) === present;
                }""",
                arg=[name, present],
            )

        names_have("cube_0", True)
        names_have("cube_late", False)
        pg.wait_for_function("() => document.querySelector('#time').innerText.startsWith('0.00')")
        slider = pg.locator("#time-slider")
        with Recording(path) as rec:
            camera = rec.graph_at(rec.start_ns).get_node("camera").id
        frame_url = f"{url}viewer/frame/{camera}/rgb"
        with pytest.raises(urllib.error.HTTPError):  # (no image yet at the start)
            urllib.request.urlopen(frame_url, timeout=5)
        slider.focus()
        slider.press("End")  # to the recording's end: played on from the start
        pg.wait_for_function("() => document.querySelector('#time').innerText.startsWith('2.00')")
        names_have("cube_late", True)
        assert _dominant(frame_url) == 1  # (the camera's last image: green)
        _select(pg, "cube_0")
        pg.locator(".edge-button", has_text="table -[RT]-> cube_0").click()
        pose = pg.locator("#pose-translation")
        pose.filter(has_text="400.0, 0.0, 25.0").wait_for()
        slider.focus()
        slider.press("Home")  # back to the start: the graph rebuilt from its first keyframe
        names_have("cube_late", False)
        pose.filter(has_text="0.0, 0.0, 25.0").wait_for()  # (the edge still selected)
        slider.focus()
        for k in range(1, 6):  # (0.1 s a page: to 0.5 s, past the first image, red)
            slider.press("PageUp")
            pg.wait_for_function(
                "t => document.querySelector('#time').innerText.startsWith(t)", arg=f"{k / 10:.2f}"
            )
        assert _dominant(frame_url) == 0
        pg.locator("#play").click()  # played at its pace, to the end
        pg.wait_for_function(  # (on its way: a pose between the first and the last)
            """() => {
                const x = parseFloat(document.querySelector('#pose-translation').innerText
                    .split(': ')[1]);
                return x > 0 && x < 400;
            }"""
        )
        names_have("cube_late", True)
        pg.wait_for_function("() => document.querySelector('#time').innerText.startsWith('2.00')")
        pose.filter(has_text="400.0, 0.0, 25.0").wait_for()
        _shot(pg, "recording")
    finally:
        ctx.close()
        p.stop()
