"""The viewer in a real browser (Debian's chromium driven by Playwright) and over raw
WebSockets: token, frames, drag, controls, slices, picking, downloads, scenes, safety, load."""

from __future__ import annotations

import asyncio
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import voxray

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"]


def _need(condition: bool, why: str) -> None:
    """Skip where a piece is missing on a developer's machine; in CI it must be there."""
    if condition:
        return
    if os.environ.get("CI"):
        pytest.fail(f"{why} (CI installs it: see run-tests.sh)")
    pytest.skip(why)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    d = tmp_path_factory.mktemp("viewer-root")
    from voxray.io import save

    save(voxray.phantoms.ellipsoid(32), d / "ellipsoid.nii.gz")
    (d / "sub").mkdir()
    _layer_files(d)
    return d


def _layer_files(d: Path) -> None:
    """Over the 64^3 ball sample (unit voxels at the origin): a label map of two halves of a
    ball, a label table naming them, and a three-frame 4D series."""
    import nibabel as nib

    z, y, x = np.mgrid[:64, :64, :64]
    inside = (x - 31.5) ** 2 + (y - 31.5) ** 2 + (z - 31.5) ** 2 <= 20 ** 2
    lab = np.where(inside, np.where(x < 32, 1, 2), 0).astype(np.uint8)
    nib.save(nib.Nifti1Image(np.ascontiguousarray(lab.T), np.eye(4)), d / "labels.nii.gz")
    (d / "labels.txt").write_text('1 255 0 0 1 1 1 "left half"\n2 0 0 255 1 1 1 "right half"\n')
    frames = np.stack([(inside * (k + 1) * 60).astype(np.float32).T for k in range(3)], axis=-1)
    nib.save(nib.Nifti1Image(frames, np.eye(4)), d / "series.nii.gz")


@pytest.fixture(scope="module")
def server(root):
    _need(shutil.which("true") is not None, "a POSIX shell")
    pytest.importorskip("aiohttp")
    proc = subprocess.Popen(
        [sys.executable, "-m", "voxray.cli", "view", "sample:ball", "--no-browser", "--port", "0", "--root", str(root),
         "--threads", "2"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    line = proc.stdout.readline()
    m = re.search(r"(http://127\.0\.0\.1:(\d+))/\?token=(\S+)", line)
    if not m:
        proc.kill()
        raise AssertionError(f"no URL from the viewer: {line!r} {proc.stderr.read()}")
    yield {"base": m.group(1), "port": int(m.group(2)), "token": m.group(3), "url": m.group(0), "proc": proc}
    if proc.poll() is None:
        proc.kill()


@pytest.fixture(scope="module")
def browser():
    _need(os.path.exists(CHROMIUM), f"{CHROMIUM} (Debian's chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _need(False, "playwright for Python")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield b
        b.close()


@pytest.fixture
def page(browser, server):
    ctx = browser.new_context(viewport={"width": 1300, "height": 800}, accept_downloads=True)
    pg = ctx.new_page()
    errors = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(server["url"])
    pg.wait_for_function("window.voxrayViewer && window.voxrayViewer.stats.frames > 0 && "
                         "window.voxrayViewer.stats.slices >= 3", timeout=30000)
    yield pg
    ctx.close()
    assert not errors, errors


def full_frame(pg, after_id=0):
    """Wait for the full-quality frame of the latest request; return it as an array."""
    pg.wait_for_function(
        f"(s => s.lastFullId === s.lastId && s.lastId > {after_id} && "
        "document.getElementById('frame').dataset.id == s.lastId && document.getElementById('frame').complete)"
        "(window.voxrayViewer.stats)", timeout=30000)
    return shown(pg)


def shown(pg):
    from PIL import Image as PILImage

    data = pg.evaluate("""async () => {
        const img = document.getElementById('frame');
        const c = document.createElement('canvas');
        c.width = img.naturalWidth; c.height = img.naturalHeight;
        c.getContext('2d').drawImage(img, 0, 0);
        return c.toDataURL('image/png');
    }""")
    import base64

    return np.asarray(PILImage.open(io.BytesIO(base64.b64decode(data.split(",")[1]))).convert("RGB")).astype(int)


def last_id(pg):
    return pg.evaluate("window.voxrayViewer.stats.lastId")


# --- HTTP --------------------------------------------------------------------------------------


def test_the_token_is_required_and_only_own_files_are_served(server):
    import urllib.error
    import urllib.request

    def status(url):
        try:
            with urllib.request.urlopen(url) as r:
                return r.status
        except urllib.error.HTTPError as e:
            return e.code

    base, token = server["base"], server["token"]
    assert status(f"{base}/") == 403
    assert status(f"{base}/?token=wrong") == 403
    assert status(f"{base}/static/viewer.js") == 403
    assert status(f"{base}/?token={token}") == 200
    assert status(f"{base}/static/viewer.js?token={token}") == 200
    for bad in ("/static/..%2Fserver.py", "/static/%2e%2e%2f%2e%2e%2fcli.py", "/static/../../cli.py",
                "/../../../etc/passwd", "/static/%2Fetc%2Fpasswd", "/static/server.py"):
        assert status(f"{base}{bad}?token={token}") in (400, 403, 404), bad


# --- the page ----------------------------------------------------------------------------------


def test_the_page_shows_a_rendered_frame(page):
    img = full_frame(page)
    # The 3D view is rendered at the size it has on the page (it fills its part of the window).
    w, h = page.evaluate("() => [document.getElementById('view3d').clientWidth, "
                         "document.getElementById('view3d').clientHeight]")
    assert img.shape == (h, w, 3)
    assert img.std() > 10  # not blank: the ball on black


def test_a_drag_changes_the_image_and_ends_in_a_full_frame(page):
    before = full_frame(page)
    box = page.locator("#frame").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.select_option("#mode", "iso")
    before = full_frame(page, last_id(page) - 1)
    page.mouse.move(x, y)
    page.mouse.down()
    for k in range(12):
        page.mouse.move(x + 12 * k, y + 5 * k)
        page.wait_for_timeout(30)
    # The last interactive frame lands before the button is let go.
    page.wait_for_function("window.voxrayViewer.stats.interactiveFrames > 0", timeout=30000)
    page.mouse.up()
    after = full_frame(page, last_id(page) - 1)
    stats = page.evaluate("window.voxrayViewer.stats")
    assert stats["interactiveFrames"] > 0
    size = page.evaluate("window.voxrayViewer.state.size")
    assert stats["lastMeta"]["width"] == size[0] and not stats["lastMeta"]["interactive"]
    assert np.abs(after - before).mean() > 1.0


def test_mode_preset_and_iso_level_each_change_the_image(page):
    mip = full_frame(page)
    page.select_option("#mode", "dvr")
    dvr = full_frame(page, last_id(page) - 1)
    assert np.abs(dvr - mip).mean() > 1.0
    page.select_option("#preset", "mr")
    mr = full_frame(page, last_id(page) - 1)
    assert np.abs(mr - dvr).mean() > 0.5
    page.select_option("#mode", "iso")
    iso = full_frame(page, last_id(page) - 1)
    page.evaluate("""() => { const el = document.getElementById('iso-level'); el.value = 0.95;
                     el.dispatchEvent(new Event('input')); el.dispatchEvent(new Event('change')); }""")
    iso2 = full_frame(page, last_id(page) - 1)
    assert np.abs(iso2 - iso).mean() > 0.2


def test_slices_show_the_volume_and_a_click_moves_the_other_crosshairs(page):
    ball = voxray.phantoms.ball(64)
    for axis in "zyx":
        idx = int(page.get_attribute(f".slice[data-axis={axis}] canvas", "data-index"))
        assert idx == 32
    # The axial slice's pixels against the volume itself.
    pix = page.evaluate("""() => { const c = document.querySelector('.slice[data-axis=z] canvas');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        return [c.width, c.height, Array.from(d.filter((_, i) => i % 4 === 0))]; }""")
    w, h, red = pix
    assert (w, h) == (64, 64)
    grey = np.asarray(red).reshape(h, w)
    inside = ball.data[32] > 0.5
    assert grey[inside].mean() > 200 and grey[~inside & (ball.data[32] == 0)].mean() < 60
    canvas = page.locator(".slice[data-axis=z] canvas")
    box = canvas.bounding_box()
    # Click at voxel column 20, row 45 of the axial slice.
    page.mouse.click(box["x"] + (20.5 / 64) * box["width"], box["y"] + (45.5 / 64) * box["height"])
    page.wait_for_function("""() => document.querySelector('.slice[data-axis=y] canvas').dataset.index == 45 &&
                              document.querySelector('.slice[data-axis=x] canvas').dataset.index == 20""",
                           timeout=20000)
    assert page.evaluate("window.voxrayViewer.state.cursor") == [32, 45, 20]
    cross = page.get_attribute(".slice[data-axis=z] canvas", "data-cross")
    assert [round(float(v)) for v in cross.split(",")] == [20, 45]


def test_save_png_and_a_scene_that_renders_the_same_from_the_shell(page, tmp_path):
    page.select_option("#mode", "dvr")
    page.check("#shade")
    frame = full_frame(page, last_id(page) - 1)
    with page.expect_download() as d:
        page.click("#save-png")
    png = tmp_path / "view.png"
    d.value.save_as(png)
    from PIL import Image as PILImage

    saved = np.asarray(PILImage.open(png).convert("RGB")).astype(int)
    assert saved.shape == frame.shape and np.array_equal(saved, frame)
    with page.expect_download() as d:
        page.click("#save-scene")
    scene = tmp_path / "scene.json"
    d.value.save_as(scene)
    assert json.loads(scene.read_text())["mode"] == "dvr"
    out = tmp_path / "poster.png"
    r = subprocess.run([sys.executable, "-m", "voxray.cli", "render", "--scene", str(scene), "-o", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    shell = np.asarray(PILImage.open(out).convert("RGB")).astype(int)
    assert np.array_equal(shell, frame)


def test_a_click_on_the_ball_moves_the_crosshair_to_its_surface(page):
    page.select_option("#mode", "iso")
    full_frame(page, last_id(page) - 1)
    box = page.locator("#frame").bounding_box()
    page.mouse.click(box["x"] + box["width"] * 0.6, box["y"] + box["height"] * 0.45)
    page.wait_for_function("window.voxrayViewer.stats.picks > 0", timeout=20000)
    pick = page.evaluate("window.voxrayViewer.stats.lastPick")
    ball = voxray.phantoms.ball(64)
    r = (3 * (ball.data >= 0.5).sum() / (4 * np.pi)) ** (1 / 3)
    vox = np.asarray(pick["voxel"])
    assert abs(np.linalg.norm(vox - 31.5) - r) < 1.0, (vox, r)
    want = [int(round(v)) for v in vox]
    page.wait_for_function(f"JSON.stringify(window.voxrayViewer.state.cursor) == '{json.dumps(want, separators=(',', ':'))}'")
    for axis, i in zip("zyx", want):
        page.wait_for_function(f"document.querySelector('.slice[data-axis={axis}] canvas').dataset.index == {i}")


# --- the WebSocket protocol --------------------------------------------------------------------


def run_async(make):
    """Run a coroutine on its own loop in a thread (Playwright's sync API holds this thread's)."""
    import concurrent.futures

    with concurrent.futures.ThreadPoolExecutor(1) as ex:
        return ex.submit(lambda: asyncio.run(make())).result()


async def _client(server):
    import aiohttp

    session = aiohttp.ClientSession()
    ws = await session.ws_connect(f"ws://127.0.0.1:{server['port']}/ws?token={server['token']}", max_msg_size=1 << 26)
    info = json.loads((await ws.receive()).data)
    assert info["type"] == "info"
    return session, ws


async def _next(ws, timeout=30):
    msg = await asyncio.wait_for(ws.receive(), timeout)
    return json.loads(msg.data) if isinstance(msg.data, str) else msg.data


SCENE = {"mode": "mip", "size": [96, 96], "camera": {"azimuth": 20}}


def test_malformed_messages_get_errors_and_the_connection_keeps_working(server):
    async def run():
        session, ws = await _client(server)
        try:
            for bad in ("not json", "[1, 2]", json.dumps({"type": 5}), json.dumps({"type": "teleport"}),
                        json.dumps({"type": "render", "id": 1, "scene": {"mode": "mpi"}}),
                        json.dumps({"type": "render", "id": 2, "scene": {"size": [10 ** 6, 4]}}),
                        json.dumps({"type": "slice", "axis": "w"}),
                        json.dumps({"type": "render", "pad": "x" * (1 << 19)})):
                await ws.send_str(bad)
                reply = await _next(ws)
                assert reply["type"] == "error" and reply["message"], (bad, reply)
            await ws.send_str(json.dumps({"type": "render", "id": 3, "scene": SCENE}))
            meta = await _next(ws)
            png = await _next(ws)
            assert meta["type"] == "frame" and meta["id"] == 3 and png[:8] == b"\x89PNG\r\n\x1a\n"
        finally:
            await session.close()

    run_async(run)


def test_opening_files_stays_under_the_root(server, root):
    async def run():
        session, ws = await _client(server)
        try:
            for bad in ("../secret.nii.gz", "/etc/passwd", "%2e%2e/x.nii.gz", "sub/../../x", str(root / "ellipsoid.nii.gz"),
                        "missing.nii.gz", ""):
                await ws.send_str(json.dumps({"type": "open", "path": bad}))
                reply = await _next(ws)
                assert reply["type"] == "error" and "`path`" in reply["message"], (bad, reply)
            await ws.send_str(json.dumps({"type": "open", "path": "ellipsoid.nii.gz"}))
            info = await _next(ws)
            assert info["type"] == "info" and info["shape"] == [32, 32, 32] and info["medical"]
        finally:
            await session.close()

    run_async(run)


def _planted(root: Path) -> tuple[bytes, list[str]]:
    """Files under the root whose voxels lie outside it (headers pointing out, a symlink) and a
    FIFO; returns the secret's bytes and the names."""
    outside = root.parent / "outside-the-root"
    outside.mkdir(exist_ok=True)
    secret = bytes(range(64))
    (outside / "secret.raw").write_bytes(secret)
    nhdr = "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 4 4\nencoding: raw\ndata file: {}\n\n"
    (root / "absolute.nhdr").write_text(nhdr.format(outside / "secret.raw"))
    (root / "relative.nhdr").write_text(nhdr.format("../outside-the-root/secret.raw"))
    (root / "escape.mhd").write_text("ObjectType = Image\nNDims = 3\nDimSize = 4 4 4\nElementType = MET_UCHAR\n"
                                     "ElementDataFile = ../outside-the-root/secret.raw\n")
    from voxray.io import save

    save(voxray.phantoms.ball(8), outside / "ball.nii.gz")
    for name in ("linked.nii.gz", "fifo.nii"):
        if (root / name).exists() or (root / name).is_symlink():
            (root / name).unlink()
    (root / "linked.nii.gz").symlink_to(outside / "ball.nii.gz")
    os.mkfifo(root / "fifo.nii")
    return secret, ["absolute.nhdr", "relative.nhdr", "escape.mhd", "linked.nii.gz", "fifo.nii"]


def test_no_file_outside_the_root_reaches_a_client(server, root):
    """Headers naming data files outside the root, a symlink out of it and a FIFO: every open and
    every mesh request is refused with one line, nothing hangs, and the secret never comes back."""
    import urllib.error
    import urllib.request

    secret, names = _planted(root)

    async def run():
        session, ws = await _client(server)
        try:
            for name in names:
                await ws.send_str(json.dumps({"type": "open", "path": name}))
                reply = await _next(ws, timeout=20)
                assert reply["type"] == "error", (name, reply)
                assert re.search(r"outside the (folder being served|root)|not a regular file \(a FIFO\)",
                                 reply["message"]), (name, reply)
            # The connection still serves the first volume.
            await ws.send_str(json.dumps({"type": "render", "id": 9, "scene": SCENE}))
            assert (await _next(ws))["type"] == "frame"
            assert (await _next(ws))[:8] == b"\x89PNG\r\n\x1a\n"
        finally:
            await session.close()

    run_async(run)
    for name in names:
        url = f"{server['base']}/api/mesh.ply?volume={name}&level=1&token={server['token']}"
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(url, timeout=20).read()
        body = e.value.read()
        assert e.value.code == 400 and secret not in body, (name, body)
    # Outside the viewer, the symlink and the headers still read (the user chose them); the
    # FIFO is refused everywhere.
    assert voxray.load(root / "relative.nhdr").data.tobytes() == secret
    with pytest.raises(voxray.ReadError, match="not a regular file"):
        voxray.load(root / "fifo.nii")


def _handshake(server, headers) -> int:
    """The HTTP status of a WebSocket upgrade with these extra headers (101 when accepted)."""
    import http.client

    conn = http.client.HTTPConnection("127.0.0.1", server["port"], timeout=20)
    conn.putrequest("GET", f"/ws?token={server['token']}", skip_host="Host" in headers)
    for k, v in {"Upgrade": "websocket", "Connection": "Upgrade", "Sec-WebSocket-Version": "13",
                 "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ==", **headers}.items():
        conn.putheader(k, v)
    conn.endheaders()
    status = conn.getresponse().status
    conn.close()
    return status


def test_the_websocket_and_the_api_refuse_other_origins(server):
    """The token cookie alone is not enough: a page on another site, or on another port of
    127.0.0.1 (which shares the cookie), is refused, as is a rebound host name."""
    import urllib.error
    import urllib.request

    own = f"http://127.0.0.1:{server['port']}"
    assert _handshake(server, {"Origin": own}) == 101
    assert _handshake(server, {}) == 101  # no Origin: not a browser page; the token decides
    for bad in ("http://evil.example.com", f"http://127.0.0.1:{server['port'] + 1}", "null",
                f"https://127.0.0.1:{server['port'] + 1}"):
        assert _handshake(server, {"Origin": bad}) == 403, bad
    assert _handshake(server, {"Host": f"evil.example.com:{server['port']}"}) == 403
    req = urllib.request.Request(f"{server['base']}/api/mesh.ply?level=1&token={server['token']}",
                                 headers={"Origin": "http://evil.example.com"})
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(req, timeout=20)
    assert e.value.code == 403 and b"cross-origin" in e.value.read()


def _rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def test_four_clients_dragging_each_get_their_last_frame(server):
    pid = server["proc"].pid

    async def one(k):
        session, ws = await _client(server)
        try:
            for i in range(1, 101):
                scene = dict(SCENE, camera={"azimuth": 3.6 * i + k, "elevation": 10})
                await ws.send_str(json.dumps({"type": "render", "id": i, "interactive": i < 100, "scene": scene}))
                await asyncio.sleep(0.002)
            got = []
            while True:
                meta = await _next(ws, timeout=60)
                assert meta["type"] == "frame", meta
                await _next(ws)
                got.append(meta["id"])
                if meta["id"] == 100:
                    break
            assert not meta["interactive"] and meta["width"] == 96
            assert got == sorted(got) and len(got) < 100  # coalesced: no queue of stale frames
        finally:
            await session.close()

    async def run():
        await asyncio.gather(*(one(k) for k in range(4)))

    before = _rss_kib(pid)
    run_async(run)
    run_async(run)
    after = _rss_kib(pid)
    assert after - before < 200 * 1024, (before, after)


def test_eight_clients_of_fifty_mixed_and_hostile_requests_leave_the_server_as_it_was(server):
    """8 clients x 50 requests (renders, slices, picks, scenes and hostile messages mixed) at
    once: every client gets answers, the server's memory comes back within 20 % of where it
    was, and the frame served afterwards is the frame served before."""
    pid = server["proc"].pid
    hostile = ['{"type": "render", "scene": {"size": [Infinity, 64]}}', '{"type": "slice", "axis": "q"}',
               '{"type": "pick", "row": NaN, "col": 1}', "not json", '{"type": "open", "path": "../x"}']

    async def reference():
        session, ws = await _client(server)
        try:
            await ws.send_str(json.dumps({"type": "render", "id": 1, "scene": SCENE}))
            await _next(ws)
            return await _next(ws)
        finally:
            await session.close()

    async def one(k):
        session, ws = await _client(server)
        answers = 0
        try:
            for i in range(50):
                kind = i % 5
                if kind == 0:
                    msg = {"type": "render", "id": i, "scene": dict(SCENE, camera={"azimuth": 7 * i + k})}
                elif kind == 1:
                    msg = {"type": "slice", "axis": "zyx"[i % 3], "index": i % 30, "id": i}
                elif kind == 2:
                    msg = {"type": "pick", "row": 40, "col": 40 + i % 10, "scene": SCENE, "id": i}
                elif kind == 3:
                    msg = {"type": "scene", "scene": SCENE}
                else:
                    await ws.send_str(hostile[i % len(hostile)])
                    continue
                await ws.send_str(json.dumps(msg))
                await asyncio.sleep(0.01)
            # Coalescing drops stale requests; drain until quiet.
            while True:
                try:
                    await _next(ws, timeout=3)
                    answers += 1
                except asyncio.TimeoutError:
                    break
        finally:
            await session.close()
        return answers

    async def load():
        return await asyncio.gather(*(one(k) for k in range(8)))

    before_png = run_async(reference)
    rss_before = _rss_kib(pid)
    answers = run_async(load)
    assert all(n >= 10 for n in answers), answers
    time.sleep(1.0)
    rss_after = _rss_kib(pid)
    assert rss_after <= 1.2 * rss_before, (rss_before, rss_after)
    assert run_async(reference) == before_png


def test_ctrl_c_stops_the_server_cleanly(root):
    pytest.importorskip("aiohttp")
    proc = subprocess.Popen([sys.executable, "-m", "voxray.cli", "view", "sample:ball", "--no-browser", "--root",
                             str(root)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert "token=" in proc.stdout.readline()
    proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 0, err
    assert "stopped" in out and "Traceback" not in err


def _start(root, *extra):
    proc = subprocess.Popen([sys.executable, "-m", "voxray.cli", "view", "sample:ball", "--no-browser", "--port", "0",
                             "--root", str(root), *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    m = re.search(r"(http://127\.0\.0\.1:(\d+))/\?token=(\S+)", line)
    assert m, line
    return proc, {"base": m.group(1), "port": int(m.group(2)), "token": m.group(3)}


def test_ctrl_c_stops_the_server_within_a_second_while_it_renders(root):
    """A render that would take minutes is running (a client asked for it); Ctrl-C cancels it
    and the server is gone within a second or two."""
    pytest.importorskip("aiohttp")
    proc, server = _start(root)
    try:
        async def run():
            session, ws = await _client(server)
            slow = {"mode": "dvr", "size": [4096, 4096], "step": 0.004, "transfer_function": {"preset": "grey"}}
            await ws.send_str(json.dumps({"type": "render", "id": 1, "scene": slow}))
            await asyncio.sleep(1.0)
            proc.send_signal(signal.SIGINT)
            t0 = time.perf_counter()
            await asyncio.get_running_loop().run_in_executor(None, proc.wait, 10)
            await session.close()
            return time.perf_counter() - t0

        took = run_async(run)
        assert proc.returncode == 0 and took < 2.0, took
    finally:
        if proc.poll() is None:
            proc.kill()


def test_hostile_messages_each_get_an_answer_and_the_connection_lives_on(server, root):
    import urllib.error
    import urllib.request

    import nibabel as nib

    nib.save(nib.Nifti1Image(np.full((6, 6, 6), np.nan, np.float32), np.eye(4)), root / "nan.nii.gz")
    hostile = [
        '{"type": "render", "id": 1, "scene": {"size": [Infinity, 64]}}',
        '{"type": "render", "id": 2, "scene": {"size": "64"}}',
        '{"type": "render", "id": 3, "scene": {"size": [64, 64], "step": NaN}}',
        '{"type": "slice", "axis": "z", "index": Infinity}',
        '{"type": "slice", "axis": "z", "index": "3"}',
        '{"type": "pick", "row": 1, "col": 1, "scene": {"size": [Infinity, 64]}}',
        '{"type": "pick", "row": Infinity, "col": 1, "scene": {"size": [64, 64]}}',
        '{"type": "scene", "scene": {"size": [Infinity, 64]}}',
        json.dumps({"type": "open", "path": "x" * 5000}),
        json.dumps({"type": "open", "path": "nan.nii.gz"}),
        json.dumps({"type": "render", "id": 4, "scene": {"size": [4096, 4096], "step": 1e-4}}),
    ]

    async def run():
        session, ws = await _client(server)
        try:
            for text in hostile:
                await ws.send_str(text)
                reply = await _next(ws, timeout=20)
                assert isinstance(reply, dict), (text, reply)
                if reply["type"] == "info":  # the all-NaN volume opened: an empty picture, not a crash
                    assert "nan.nii.gz" in reply["name"], reply
                    await ws.send_str(json.dumps({"type": "open", "path": "ellipsoid.nii.gz"}))
                    assert (await _next(ws))["type"] == "info"
                    continue
                assert reply["type"] == "error" and reply["message"] and len(reply["message"]) < 400, (text, reply)
            await ws.send_str(json.dumps({"type": "render", "id": 9, "scene": SCENE}))
            meta = await _next(ws)
            png = await _next(ws)
            assert meta["type"] == "frame" and meta["id"] == 9 and png[:8] == b"\x89PNG\r\n\x1a\n"
        finally:
            await session.close()

    run_async(run)
    url = f"{server['base']}/api/mesh.ply?volume={'x' * 5000}&level=1&token={server['token']}"
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(url, timeout=20)
    assert e.value.code == 400


def test_a_newer_frame_cancels_the_one_being_rendered(server):
    """A drag asks for frames faster than they render: the slow one in progress is cancelled
    and the latest one arrives without waiting for it."""
    async def run():
        session, ws = await _client(server)
        try:
            slow = {"mode": "dvr", "size": [1536, 1536], "step": 0.02, "transfer_function": {"preset": "grey"}}
            await ws.send_str(json.dumps({"type": "render", "id": 1, "scene": slow}))
            await asyncio.sleep(0.5)
            t0 = time.perf_counter()
            await ws.send_str(json.dumps({"type": "render", "id": 2, "scene": SCENE}))
            meta = await _next(ws, timeout=20)
            took = time.perf_counter() - t0
            await _next(ws)
            return meta, took
        finally:
            await session.close()

    meta, took = run_async(run)
    assert meta["type"] == "frame" and meta["id"] == 2 and took < 3.0, (meta, took)


def test_a_connection_that_never_finishes_its_request_is_closed(root):
    import socket

    pytest.importorskip("aiohttp")
    proc, server = _start(root, "--idle-timeout", "1")
    try:
        s = socket.create_connection(("127.0.0.1", server["port"]), timeout=10)
        s.sendall(b"GET /?token=" + server["token"].encode() + b" HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # no end
        t0 = time.perf_counter()
        assert s.recv(100) == b""  # closed by the server
        assert time.perf_counter() - t0 < 8
        s.close()
    finally:
        proc.kill()


def test_interactive_frames_of_a_multiscale_zarr_use_the_coarser_level(tmp_path):
    pytest.importorskip("aiohttp")
    import zarr

    ball = voxray.phantoms.ball(64).data
    root = zarr.open_group(str(tmp_path / "ms.zarr"), mode="w", zarr_format=2)
    root.create_array("0", shape=ball.shape, dtype=ball.dtype, chunks=(32, 32, 32))[...] = ball
    half = ball.reshape(32, 2, 32, 2, 32, 2).mean(axis=(1, 3, 5)).astype(ball.dtype)
    root.create_array("1", shape=half.shape, dtype=half.dtype, chunks=(32, 32, 32))[...] = half
    root.attrs["multiscales"] = [{
        "version": "0.4", "axes": [{"name": a, "type": "space"} for a in "zyx"],
        "datasets": [{"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [1, 1, 1]}]},
                     {"path": "1", "coordinateTransformations": [{"type": "scale", "scale": [2, 2, 2]},
                                                                 {"type": "translation", "translation": [0.5] * 3}]}],
    }]
    proc = subprocess.Popen([sys.executable, "-m", "voxray.cli", "view", str(tmp_path / "ms.zarr"), "--no-browser"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        m = re.search(r"127\.0\.0\.1:(\d+)/\?token=(\S+)", proc.stdout.readline())
        server = {"port": int(m.group(1)), "token": m.group(2)}

        async def run():
            from PIL import Image as PILImage

            session, ws = await _client(server)
            try:
                out = {}
                for interactive in (True, False):
                    await ws.send_str(json.dumps({"type": "render", "id": 1, "interactive": interactive,
                                                  "scene": {"mode": "mip", "size": [64, 64]}}))
                    meta = await _next(ws)
                    png = await _next(ws)
                    out[interactive] = (meta, np.asarray(PILImage.open(io.BytesIO(png))))
                return out
            finally:
                await session.close()

        out = run_async(run)
    finally:
        proc.kill()
    assert out[True][0]["level"] == 1 and out[False][0]["level"] == 0
    coarse, fine = out[True][1].astype(float), out[False][1].astype(float)
    assert coarse.shape == (32, 32) and fine.shape == (64, 64)
    # The same ball in the same place at both levels.
    fine_small = fine.reshape(32, 2, 32, 2).mean(axis=(1, 3))
    assert np.abs(coarse - fine_small).mean() < 20


def test_opening_another_file_resets_what_depends_on_the_data(page):
    """Crop, window/level and the transfer function of one file do not carry over to the next
    (the issue: the DICOM head opened half cropped and saturated after engine)."""
    page.fill("#window", "0.2")
    page.fill("#level", "0.9")
    page.dispatch_event("#window", "change")
    page.evaluate("() => { const v = window.voxrayViewer; v.state.crop = [0.2, 0.8, 0, 1, 0, 1]; "
                  "v.state.preset = 'mr'; }")
    page.select_option("#mode", "dvr")
    n = page.evaluate("() => window.voxrayViewer.stats.frames")
    page.fill("#open-path", "ellipsoid.nii.gz")
    page.click("#open")
    page.wait_for_function(f"() => window.voxrayViewer.state.info.name.includes('ellipsoid') && "
                           f"window.voxrayViewer.stats.frames > {n}", timeout=30000)
    state = page.evaluate("() => { const s = window.voxrayViewer.state; return {crop: s.crop, window: s.window, "
                          "level: s.level, preset: s.preset, mode: s.mode, w: document.getElementById('window').value}; }")
    assert state["crop"] == [0, 1, 0, 1, 0, 1]
    assert state["window"] is None and state["level"] is None and state["w"] == ""
    assert state["preset"] == "auto"
    assert state["mode"] == "dvr"  # how to look (not what the data needs) carries over


def _boxes_overlap(a, b) -> bool:
    return not (a["x"] + a["width"] <= b["x"] + 0.5 or b["x"] + b["width"] <= a["x"] + 0.5
                or a["y"] + a["height"] <= b["y"] + 0.5 or b["y"] + b["height"] <= a["y"] + 0.5)


@pytest.mark.parametrize("width, height", [(900, 600), (1920, 1080)])
def test_the_panels_never_overlap_and_the_3d_view_follows_the_window(browser, server, width, height):
    ctx = browser.new_context(viewport={"width": width, "height": height})
    pg = ctx.new_page()
    try:
        pg.goto(server["url"])
        pg.wait_for_function("window.voxrayViewer && window.voxrayViewer.stats.frames > 0 && "
                             "window.voxrayViewer.stats.slices >= 3", timeout=30000)
        pg.fill("#open-path", "x" * 300)  # a long path stays in the sidebar
        names = ["#controls", "#view3d"] + [f".slice[data-axis={a}]" for a in "zyx"]
        boxes = {n: pg.locator(n).bounding_box() for n in names}
        for i, a in enumerate(names):
            assert boxes[a]["x"] >= 0 and boxes[a]["x"] + boxes[a]["width"] <= width + 0.5, a
            assert boxes[a]["y"] >= 0 and boxes[a]["y"] + boxes[a]["height"] <= height + 0.5, a
            for b in names[i + 1:]:
                assert not _boxes_overlap(boxes[a], boxes[b]), (a, b)
        # Each slice canvas and the 3D view's edge labels stay inside their own panel.
        for a in "zyx":
            c, p = pg.locator(f".slice[data-axis={a}] canvas").bounding_box(), boxes[f".slice[data-axis={a}]"]
            assert c["x"] >= p["x"] - 0.5 and c["x"] + c["width"] <= p["x"] + p["width"] + 0.5
        assert pg.evaluate("document.getElementById('controls').scrollWidth <= "
                           "document.getElementById('controls').clientWidth + 1")
        # The 3D frame is rendered at the view's size, and again when the window changes.
        size = pg.evaluate("window.voxrayViewer.state.size")
        view = boxes["#view3d"]
        assert abs(size[0] - view["width"]) <= 1 and abs(size[1] - view["height"]) <= 1
        pg.set_viewport_size({"width": width - 200, "height": height - 100})
        pg.wait_for_function(f"window.voxrayViewer.stats.lastMeta.width < {size[0]} && "
                             "!window.voxrayViewer.stats.lastMeta.interactive", timeout=30000)
    finally:
        ctx.close()


def test_wheel_pages_a_slice_and_right_drag_sets_window_and_level(page):
    box = page.locator(".slice[data-axis=z] canvas")
    before = int(box.get_attribute("data-index"))
    b = box.bounding_box()
    page.mouse.move(b["x"] + b["width"] / 2, b["y"] + b["height"] / 2)
    for _ in range(3):
        page.mouse.wheel(0, 100)
        page.wait_for_timeout(50)
    page.wait_for_function(f"Number(document.querySelector('.slice[data-axis=z] canvas').dataset.index) "
                           f"=== {before + 3}", timeout=30000)
    assert page.evaluate("window.voxrayViewer.state.window") is None
    n = last_id(page)
    page.mouse.down(button="right")
    page.mouse.move(b["x"] + b["width"] / 2 + 40, b["y"] + b["height"] / 2 + 20, steps=4)
    page.mouse.up(button="right")
    state = page.evaluate("() => ({w: window.voxrayViewer.state.window, l: window.voxrayViewer.state.level, "
                          "rr: window.voxrayViewer.state.info.robust_range, "
                          "fw: document.getElementById('window').value})")
    span = state["rr"][1] - state["rr"][0]
    assert state["w"] > span and state["l"] < (state["rr"][0] + state["rr"][1]) / 2  # wider, lower
    assert float(state["fw"]) == pytest.approx(state["w"], rel=1e-4)
    full_frame(page, n)  # and the view was rendered with it


def test_question_mark_lists_the_shortcuts_and_the_editor_sets_colours(page):
    page.locator("#view3d").focus()
    page.keyboard.press("?")
    assert page.locator("#help").is_visible() and "right-drag" in page.inner_text("#help")
    page.keyboard.press("Escape")
    assert page.locator("#help").count() == 0
    page.select_option("#mode", "dvr")
    full_frame(page, last_id(page) - 1)
    tf = page.evaluate("window.voxrayViewer.state.tf")
    p = tf[-1]
    ed = page.locator("#tf-editor").bounding_box()
    lo, hi = page.evaluate("window.voxrayViewer.state.info.range")
    x = ed["x"] + (p[0] - lo) / (hi - lo or 1) * ed["width"]
    y = ed["y"] + (1 - p[4]) * ed["height"]
    page.mouse.click(min(x, ed["x"] + ed["width"] - 1), max(y, ed["y"] + 1))
    n = last_id(page)
    page.locator("#tf-colour").evaluate("(el) => { el.value = '#ff0000'; el.dispatchEvent(new Event('input')); }")
    last = page.evaluate("window.voxrayViewer.state.tf")[-1]
    assert last[1:4] == [1, 0, 0]
    full_frame(page, n)


def test_picks_measure_and_the_sphere_at_the_cursor_has_its_statistics(page):
    from voxray.measure import roi_stats

    page.select_option("#mode", "iso")
    full_frame(page, last_id(page) - 1)
    box = page.locator("#frame").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    worlds = []
    for dx in (0, box["width"] / 8):
        n = page.evaluate("window.voxrayViewer.stats.picks")
        page.mouse.click(cx + dx, cy)
        page.wait_for_function(f"window.voxrayViewer.stats.picks > {n}", timeout=30000)
        worlds.append(page.evaluate("window.voxrayViewer.stats.lastPick.world"))
    d = float(np.linalg.norm(np.subtract(worlds[1], worlds[0])))
    assert d > 1
    assert f"distance {d:.2f}" in page.inner_text("#measure")
    page.fill("#roi-radius", "5")
    page.click("#roi")
    page.wait_for_function("window.voxrayViewer.stats.lastRoi", timeout=30000)
    got = page.evaluate("window.voxrayViewer.stats.lastRoi")
    cursor = page.evaluate("window.voxrayViewer.state.cursor")  # (z, y, x) of the last pick
    ball = voxray.load("sample:ball")
    centre = ball.index_to_world([cursor[2], cursor[1], cursor[0]])
    want = roi_stats(ball, centre=centre, radius=5)
    assert got["voxels"] == want["voxels"] > 0 and got["mean"] == pytest.approx(want["mean"])
    # The figure furniture goes on the frames (and so on the saved PNG).
    page.select_option("#mode", "mip")
    plain = full_frame(page, last_id(page) - 1)
    page.check("#figure")
    fig = full_frame(page, last_id(page) - 1)
    assert fig.shape == plain.shape and (fig != plain).any(axis=2).sum() > 200


@pytest.mark.parametrize("stored", ["lps", "tilted"])
def test_the_coronal_panel_shows_superior_up_for_any_storage(page, root, stored):
    """The orientation phantom stored with x and y flipped (LPS) or tilted: the page's coronal
    panel has S at the top and the +z cylinder above the crosshair."""
    from voxray.io import save

    ph = voxray.phantoms.orientation(40)
    n = ph.shape[0] - 1
    if stored == "lps":
        vol = voxray.Volume(np.ascontiguousarray(ph.data[:, ::-1, ::-1]), origin=(n, n, 0),
                            direction=np.diag([-1.0, -1.0, 1.0]))
    else:
        t = np.radians(20)
        vol = voxray.Volume(ph.data, direction=[[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    save(vol, root / f"orient-{stored}.nii.gz")
    page.fill("#open-path", f"orient-{stored}.nii.gz")
    page.click("#open")
    page.wait_for_function("window.voxrayViewer.state.info.name.includes('orient') && "
                           "[...document.querySelectorAll('.slice .caption')].some(c => c.textContent.startsWith('coronal'))",
                           timeout=30000)
    panel = page.locator(".slice", has=page.locator(".caption", has_text="coronal"))
    assert panel.locator(".labels .top").inner_text() == "S"
    assert panel.locator(".labels .left").inner_text() == "R"
    img = page.evaluate("""() => { const box = [...document.querySelectorAll('.slice')].find(
            b => b.querySelector('.caption').textContent.startsWith('coronal'));
        const c = box.querySelector('canvas'); const g = c.getContext('2d');
        const d = g.getImageData(0, 0, c.width, c.height).data;
        return {w: c.width, h: c.height, d: Array.from(d)}; }""")
    a = np.asarray(img["d"], dtype=np.uint8).reshape(img["h"], img["w"], 4)[..., 0].astype(int)
    rows = np.nonzero((a > 110) & (a < 150))[0]  # the cylinder (0.5 of the slice's range)
    assert len(rows) and rows.mean() < 0.45 * img["h"]


# --- layers and time ---------------------------------------------------------------------------


def test_layers_over_the_protocol_only_what_was_added_and_only_under_the_root(server, root):
    async def run():
        session, ws = await _client(server)
        try:
            await ws.send_json({"type": "layer", "id": 1, "path": "labels.nii.gz", "kind": "labels",
                                "table": "labels.txt"})
            reply = await _next(ws)
            assert reply["type"] == "layer", reply
            assert [(lab["value"], lab["name"]) for lab in reply["labels"]] == [(1, "left half"), (2, "right half")]
            key, table = reply["key"], reply["table"]
            dvr = {"mode": "dvr", "size": [64, 64], "camera": {"azimuth": 0},
                   "transfer_function": {"points": [[0, 0, 0, 0, 0], [1, 1, 1, 1, 0.0]]}}
            scene = {**dvr, "layers": [{"volume": key, "labels": table}]}
            await ws.send_json({"type": "render", "id": 2, "scene": scene})
            meta = await _next(ws)
            png = await _next(ws)
            assert meta["type"] == "frame", meta
            from PIL import Image as PILImage

            rgb = np.asarray(PILImage.open(io.BytesIO(png)).convert("RGB")).astype(int)
            assert ((rgb[..., 0] > 200) & (rgb[..., 2] < 50)).any()  # left half in red
            assert ((rgb[..., 2] > 200) & (rgb[..., 0] < 50)).any()  # right half in blue
            # A click on the ball names the label under it.
            await ws.send_json({"type": "pick", "id": 3, "scene": scene, "row": 32, "col": 20})
            pick = await _next(ws)
            assert pick["type"] == "pick" and pick["labels"][0]["value"] in (1, 2), pick
            assert pick["labels"][0]["name"] in ("left half", "right half")
            # A layer the client never added is not read, nor one outside the root.
            other = {**dvr, "layers": [{"volume": str(root / "ellipsoid.nii.gz")}]}
            await ws.send_json({"type": "render", "id": 4, "scene": other})
            err = await _next(ws)
            assert err["type"] == "error" and "was not added" in err["message"], err
            await ws.send_json({"type": "layer", "id": 5, "path": "../outside.nii.gz", "kind": "overlay"})
            err = await _next(ws)
            assert err["type"] == "error" and "root" in err["message"], err
            # The slices draw the labels over the grey base.
            await ws.send_json({"type": "slice", "id": 6, "axis": "z", "index": 32,
                                "layers": [{"volume": key, "labels": table}]})
            meta = await _next(ws)
            png = await _next(ws)
            rgb = np.asarray(PILImage.open(io.BytesIO(png)).convert("RGB")).astype(int)
            assert meta["type"] == "slice" and (rgb[..., 0] - rgb[..., 2] > 100).any()
        finally:
            await ws.close()
            await session.close()

    run_async(run)


def test_the_layers_panel_adds_a_label_map_with_its_list_and_toggles(page):
    page.select_option("#mode", "dvr")
    # A clear volume, so that the labels inside the ball show.
    page.evaluate("() => { const v = window.voxrayViewer; v.state.tf = [[0, 0, 0, 0, 0], [1, 1, 1, 1, 0]]; "
                  "v.requestRender(false); }")
    page.fill("#layer-path", "labels.nii.gz")
    page.select_option("#layer-kind", "labels")
    page.fill("#layer-table", "labels.txt")
    before = full_frame(page)
    n = last_id(page)
    page.click("#layer-add")
    page.wait_for_selector(".label-list label", timeout=30000)
    names = page.eval_on_selector_all(".label-list label", "els => els.map(e => e.textContent)")
    assert names == ["1 left half", "2 right half"]
    fused = full_frame(page, n)
    assert np.abs(fused - before).max() > 50
    red = ((fused[..., 0] > 150) & (fused[..., 2] < 80)).sum()
    assert red > 50
    n = last_id(page)
    page.uncheck(".label-list input[data-value='1']")
    hidden = full_frame(page, n)
    assert ((hidden[..., 0] > 150) & (hidden[..., 2] < 80)).sum() < red / 4  # the left half's red is gone


def test_a_4d_series_opens_with_a_time_slider(page):
    n = page.evaluate("() => window.voxrayViewer.stats.frames")
    page.fill("#open-path", "series.nii.gz")
    page.click("#open")
    page.wait_for_function(f"() => window.voxrayViewer.state.info.name.includes('series') && "
                           f"window.voxrayViewer.stats.frames > {n}", timeout=30000)
    assert page.is_visible("#time")
    assert page.text_content("#time-value") == "1 / 3"
    assert page.evaluate("() => window.voxrayViewer.state.info.range[1]") == pytest.approx(60)
    page.evaluate("() => { const t = document.getElementById('time'); t.value = '2'; "
                  "t.dispatchEvent(new Event('change')); }")
    page.wait_for_function("() => window.voxrayViewer.state.info.frame === 2", timeout=30000)
    assert page.evaluate("() => window.voxrayViewer.state.info.range[1]") == pytest.approx(180)
    assert page.text_content("#time-value") == "3 / 3"
