"""The notebook widget: its protocol answers, scene and pick from Python, and the widget in a real
JupyterLab (started here on 127.0.0.1 with a token, driven by Playwright in Debian's chromium);
and docs/notebook.ipynb executed end to end by nbclient."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

import voxray
from voxray import Camera

ROOT = Path(__file__).resolve().parents[1]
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


def _widget(**kw):
    try:
        import anywidget  # noqa: F401
    except ImportError:
        _need(False, "anywidget")
    w = voxray.show("sample:orientation", **kw)
    sent = []
    w.send = lambda content, buffers=None: sent.append((content, buffers))
    return w, sent


def test_widget_answers_the_viewer_protocol():
    w, sent = _widget(mode="dvr", size=64)
    w._answer(w, {"type": "render", "id": 1, "scene": w._scene}, [])
    w._answer(w, {"type": "slice", "id": 2, "axis": "y", "index": 5}, [])
    w._answer(w, {"type": "pick", "id": 3, "scene": w._scene, "row": 32, "col": 32}, [])
    w._answer(w, {"type": "render", "id": 4, "scene": {"mode": "nope"}}, [])
    kinds = [(m["type"], m.get("id")) for m, _ in sent]
    assert kinds == [("frame", 1), ("slice", 2), ("pick", 3), ("error", 4)]
    from PIL import Image
    import io

    frame = np.asarray(Image.open(io.BytesIO(sent[0][1][0])))
    want = voxray.render(voxray.load("sample:orientation"), "dvr", size=64)
    assert frame.shape[:2] == (64, 64) and frame.max() > 0
    # The frame is the scene's render, mapped to 8 bits as `voxray render` writes it.
    assert np.array_equal(frame[..., :3], want.to_uint8()[..., :3])
    assert w.picked is not None and len(w.picked["world"]) == 3
    assert "mode" in sent[3][0]["message"]


def test_scene_from_python_sets_the_view_and_renders_as_that_scene(tmp_path):
    w, _ = _widget(mode="mip", size=48)
    vol = voxray.load("sample:orientation")
    w.scene = w.scene.with_(camera={"azimuth": 90, "elevation": 30})
    want = voxray.render(vol, "mip", camera=Camera(azimuth=90, elevation=30), size=48)
    # The page keeps a look-at camera; it renders as the orbit camera it came from.
    assert np.abs(w.render().values - want.values).max() <= 1e-4 * float(want.values.max())
    path = w.save(tmp_path / "view.png")
    from PIL import Image

    assert np.asarray(Image.open(path)).shape == (48, 48)
    w.scene = {"mode": "xray", "size": [32, 24]}
    assert w.scene.mode == "xray" and tuple(w.scene.size) == (32, 24)
    with pytest.raises(voxray.ParameterError, match="`scene`"):
        w.scene = 3


def test_two_widgets_share_nothing():
    a, sent_a = _widget(mode="mip", size=32)
    b, sent_b = _widget(mode="dvr", size=40)
    a.scene = a.scene.with_(camera={"azimuth": 45})
    assert b.scene.mode == "dvr" and tuple(b.scene.size) == (40, 40)
    assert a._scene["camera"] != b._scene["camera"]
    a._answer(a, {"type": "pick", "id": 1, "scene": a._scene, "row": 16, "col": 16}, [])
    assert a.picked is not None and b.picked is None
    assert sent_b == []


def test_docs_notebook_runs(tmp_path):
    nbformat = pytest.importorskip("nbformat")
    try:
        from nbclient import NotebookClient
    except ImportError:
        _need(False, "nbclient")
    _need(_has_kernel(), "ipykernel")
    nb = nbformat.read(ROOT / "docs" / "notebook.ipynb", as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    assert any("application/vnd.jupyter.widget-view+json" in o.get("data", {}) for o in outputs)
    assert any("image/gif" in o.get("data", {}) for o in outputs)
    assert any("'view.png'" in o.get("data", {}).get("text/plain", "") for o in outputs)


def _has_kernel() -> bool:
    try:
        import ipykernel  # noqa: F401
    except ImportError:
        return False
    return True


# -- the widget in a real JupyterLab -------------------------------------------------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    try:
        import jupyterlab  # noqa: F401
        import anywidget  # noqa: F401
    except ImportError:
        _need(False, "jupyterlab and anywidget")
    _need(_has_kernel(), "ipykernel")
    _need(os.path.exists(CHROMIUM), f"{CHROMIUM} (Debian's chromium)")
    import nbformat

    root = tmp_path_factory.mktemp("lab")
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbformat.v4.new_code_cell("import voxray\nw = voxray.show('sample:orientation', mode='mip', size=256)\nw")]
    nbformat.write(nb, root / "widget.ipynb")
    port, token = _free_port(), "voxray-test-" + os.urandom(8).hex()
    env = dict(os.environ, JUPYTER_CONFIG_DIR=str(root / ".config"), JUPYTER_RUNTIME_DIR=str(root / ".runtime"),
               JUPYTERLAB_WORKSPACES_DIR=str(root / ".workspaces"))
    proc = subprocess.Popen(
        [sys.executable, "-m", "jupyterlab", "--no-browser", f"--port={port}", "--ServerApp.ip=127.0.0.1",
         f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={root}", "--LabApp.expose_app_in_browser=True",
         "--ServerApp.port_retries=0", "--allow-root"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, cwd=root,
    )
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while True:
        try:
            with urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=2) as r:
                if r.status == 200:
                    break
        except OSError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"JupyterLab did not start: {proc.stderr.read().decode()[-2000:]}")
        time.sleep(0.5)
    yield {"base": base, "token": token}
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()


def _run_cell(page, code: str) -> None:
    page.evaluate("""async (code) => {
        const app = window.jupyterapp;
        const nb = app.shell.currentWidget.content;
        const n = nb.model.cells.length;
        nb.model.sharedModel.insertCell(n, {cell_type: "code", source: code});
        nb.activeCellIndex = n;
        await app.commands.execute("notebook:run-cell");
    }""", code)


def _frames(page) -> int:
    return int(page.get_attribute(".voxray-widget img.vx-frame", "data-frames") or 0)


def _settled(page, more_than: int, timeout: float = 60) -> None:
    """Wait for a full-quality frame after frame number ``more_than``."""
    page.wait_for_function(
        """(n) => { const i = document.querySelector('.voxray-widget img.vx-frame');
                    return i && Number(i.dataset.frames || 0) > n && i.dataset.interactive === 'false'
                           && i.complete && i.naturalWidth > 0; }""",
        arg=more_than, timeout=timeout * 1000)


def test_widget_in_jupyterlab(lab):
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _need(False, "playwright for Python")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.goto(f"{lab['base']}/lab/tree/widget.ipynb?token={lab['token']}")
            page.wait_for_function("() => window.jupyterapp && window.jupyterapp.shell.currentWidget "
                                   "&& window.jupyterapp.shell.currentWidget.sessionContext "
                                   "&& window.jupyterapp.shell.currentWidget.sessionContext.session "
                                   "&& window.jupyterapp.shell.currentWidget.sessionContext.session.kernel",
                                   timeout=120_000)
            page.evaluate("() => window.jupyterapp.commands.execute('notebook:run-all-cells')")
            _settled(page, 0, timeout=120)
            frame = page.locator(".voxray-widget img.vx-frame")
            before = frame.screenshot()

            # A drag turns the view: interactive frames while it moves, then a full one.
            n = _frames(page)
            box = frame.bounding_box()
            cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            page.mouse.move(cx, cy)
            page.mouse.down()
            for k in range(1, 9):
                page.mouse.move(cx + 12 * k, cy + 3 * k)
            page.mouse.up()
            _settled(page, n)
            after = frame.screenshot()
            assert after != before

            # A click picks: the world point reaches Python.
            page.mouse.click(cx, cy)
            page.wait_for_function("() => document.querySelector('.voxray-widget .vx-status')"
                                   ".textContent.startsWith('picked')", timeout=60_000)
            _run_cell(page, "print('PICKED', w.picked)")
            page.wait_for_function("() => [...document.querySelectorAll('.jp-OutputArea-output')]"
                                   ".some(e => e.textContent.includes(\"PICKED {'world': [\"))", timeout=60_000)

            # The scene set from Python changes the frame.
            n = _frames(page)
            _run_cell(page, "w.scene = w.scene.with_(camera={'azimuth': 90, 'elevation': 0})")
            _settled(page, n)
            assert frame.screenshot() != after
            # ... and the widget's scene read back from Python is what it shows.
            _run_cell(page, "import numpy as np, voxray\n"
                            "ref = voxray.render(voxray.load('sample:orientation'), 'mip', size=256, "
                            "camera=voxray.Camera(azimuth=90))\n"
                            "print('SAME', bool(np.abs(w.render().values - ref.values).max() < 1e-3))")
            page.wait_for_function("() => [...document.querySelectorAll('.jp-OutputArea-output')]"
                                   ".some(e => e.textContent.includes('SAME True'))", timeout=60_000)
        finally:
            browser.close()


def test_show_refuses_what_it_cannot_show():
    try:
        import anywidget  # noqa: F401
    except ImportError:
        _need(False, "anywidget")
    with pytest.raises(voxray.ParameterError, match="`source`"):
        voxray.show(42)
    with pytest.raises(voxray.ParameterError, match="`scene`"):
        voxray.show("sample:ball", colour="red")
    with pytest.raises(voxray.ReadError):
        voxray.show(str(ROOT / "no-such-file.nii.gz"))
