"""The viewer's web server (aiohttp): static page, token check, a WebSocket per tab.

Every request carries the per-run token (query ``token=`` or the cookie the page sets); without
it the answer is 403. A request with an ``Origin`` header must come from the server's own
origin, and the ``Host`` it names must be this machine's loopback (unless the server listens on
another address), as Jupyter checks: a page elsewhere, or on another port of 127.0.0.1 (which
shares the cookie), cannot drive the viewer. Only the package's own static files are served,
by name from a fixed list, and volumes only from under ``root``: every file a volume's reader
opens, data files named by headers included, must resolve under it (see
:mod:`voxray.io.paths`). Each WebSocket connection keeps its own state; its
render, slice and pick requests are coalesced per kind, latest wins, so a fast drag never
builds a queue. Rendering runs on worker threads (the core releases the GIL).
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import secrets
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from urllib.parse import unquote

from voxray._errors import CancelledError, ParameterError, VoxrayError
from voxray.viewer import frames

STATIC = Path(__file__).with_name("static")
#: Largest WebSocket message a client may send; larger ones get an error reply. The transport
#: takes up to TRANSPORT_LIMIT so that the reply can be sent instead of closing the socket.
MAX_MESSAGE = 1 << 18
#: Longest file name a client may ask to open.
MAX_NAME = 1024
TRANSPORT_LIMIT = 1 << 24
_LOOPBACK = ("127.0.0.1", "localhost", "::1")
_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css", ".svg": "image/svg+xml"}


class Viewer:
    """The server's state: the token, the root folder and the volumes loaded so far.

    Parameters
    ----------
    source : str
        The first volume: a path or ``sample:NAME``.
    root : Path
        Files the page may open must lie under this folder.
    token : str, optional
        The access token (default: a random one).
    threads : int, optional
        Threads per render (default: all cores).
    """

    def __init__(self, source: str, root: Path, token: str | None = None, threads: int | None = None,
                 host: str = "127.0.0.1") -> None:
        self.token = token or secrets.token_urlsafe(18)
        self.root = Path(root).resolve()
        # Host names a request may use; None (listening on every address) takes any.
        self.hosts = None if host in ("0.0.0.0", "::", "") else {host.lower(), *_LOOPBACK}
        self.threads = threads
        self.static = {p.name: p for p in STATIC.iterdir() if p.suffix in _TYPES}
        self.pool = ThreadPoolExecutor(max_workers=4, thread_name_prefix="voxray-render")
        self.volumes: dict[str, frames.Loaded] = {}
        # The renders running for every session, cancelled at shutdown.
        self.sessions: set[Session] = set()
        self.first = self._load(source, confine=False)

    def _load(self, source: str, confine: bool = True, frame: int | None = None) -> frames.Loaded:
        """The volume ``source`` (of a series, ``frame``), loaded once; files a client asked
        for are read confined to the root (the first volume is the user's own choice, wherever
        its data lie)."""
        from voxray.io.paths import confined

        key = source if frame is None else f"{source}#{int(frame)}"
        if key not in self.volumes:
            with confined(self.root if confine else None):
                self.volumes[key] = frames.load(source, source, frame)
            if len(self.volumes) > 4:  # keep memory bounded: drop the oldest other volume
                oldest = next(k for k in self.volumes if k != key)
                del self.volumes[oldest]
        return self.volumes[key]

    def _layer(self, source: str, kind: str, table_source: str | None):
        """A layer's volume (and label table) a client asked for, read confined to the root."""
        from voxray.io.paths import confined
        from voxray.labels import read_label_table

        with confined(self.root):
            vol = self._load(source).volume
            table = read_label_table(table_source) if table_source else None
        return vol, table

    def resolve(self, text: str) -> str:
        """A path the page asked to open, checked to lie under the root; or ``sample:NAME``."""
        if not isinstance(text, str) or not text or "\x00" in text:
            raise ParameterError("invalid parameter `path`: give a file under the viewer's root")
        if text.startswith("sample:"):
            return text
        rel = unquote(text)
        candidate = Path(rel)
        if candidate.is_absolute() or ".." in candidate.parts:
            raise ParameterError(f"invalid parameter `path`: {text!r} must be relative to the root, without '..'")
        full = (self.root / candidate).resolve()
        if not full.is_relative_to(self.root):
            raise ParameterError(f"invalid parameter `path`: {text!r} leads outside the root")
        if not full.exists():
            raise ParameterError(f"invalid parameter `path`: {text!r} does not exist under the root")
        return str(full)

    # -- HTTP --------------------------------------------------------------------------------

    def app(self):
        from aiohttp import web

        @web.middleware
        async def guard(request, handler):
            refused = self.refuse_origin(request.headers.get("Host"), request.headers.get("Origin"))
            if refused:
                return web.Response(status=403, text=f"voxray: {refused}\n")
            token = request.query.get("token") or request.cookies.get("voxray_token")
            if not token or not secrets.compare_digest(token, self.token):
                return web.Response(status=403, text="voxray: a valid token is required\n")
            return await handler(request)

        app = web.Application(middlewares=[guard], client_max_size=MAX_MESSAGE)
        app.router.add_get("/", self.index)
        app.router.add_get("/static/{name}", self.static_file)
        app.router.add_get("/ws", self.websocket)
        app.router.add_get("/api/mesh.ply", self.mesh)
        app.on_shutdown.append(self._shutdown)
        return app

    def refuse_origin(self, host: str | None, origin: str | None) -> str | None:
        """Why a request with these ``Host`` and ``Origin`` headers is refused, or None.

        Examples
        --------
        >>> from voxray.viewer.server import Viewer
        >>> v = Viewer.__new__(Viewer); v.hosts = {"127.0.0.1", "localhost", "::1"}
        >>> v.refuse_origin("127.0.0.1:8000", "http://127.0.0.1:8000") is None
        True
        >>> v.refuse_origin("127.0.0.1:8000", "http://127.0.0.1:9999")
        "cross-origin request from 'http://127.0.0.1:9999' refused (this viewer is http://127.0.0.1:8000)"
        """
        from urllib.parse import urlsplit

        if not host:
            return "a request needs a Host header"
        try:
            hostname = urlsplit(f"//{host}").hostname or ""
        except ValueError:
            return f"bad Host header {host[:80]!r}"
        if self.hosts is not None and hostname.lower() not in self.hosts:
            return f"requests for host {hostname[:80]!r} are refused (this viewer serves {sorted(self.hosts)[0]})"
        if origin is None:
            return None  # not a browser's cross-site request: the token decides
        try:
            o = urlsplit(origin)
            same = o.scheme in ("http", "https") and o.netloc.lower() == host.lower() and not o.path.strip("/")
        except ValueError:
            same = False
        if not same:
            return f"cross-origin request from {origin[:80]!r} refused (this viewer is http://{host[:80]})"
        return None

    async def _shutdown(self, app) -> None:
        for session in list(self.sessions):
            session.cancel_all()
        self.pool.shutdown(wait=False, cancel_futures=True)

    async def index(self, request):
        from aiohttp import web

        resp = web.Response(body=(STATIC / "index.html").read_bytes(), content_type="text/html")
        resp.set_cookie("voxray_token", self.token, httponly=True, samesite="Strict")
        return resp

    async def static_file(self, request):
        from aiohttp import web

        path = self.static.get(request.match_info["name"])
        if path is None:
            return web.Response(status=404, text="voxray: no such file\n")
        return web.Response(body=path.read_bytes(), content_type=_TYPES[path.suffix])

    async def mesh(self, request):
        from aiohttp import web

        try:
            name = request.query.get("volume")
            if name is not None and len(name) > MAX_NAME:
                raise ParameterError(f"invalid parameter `volume`: a name of {len(name)} characters is over the "
                                     f"limit of {MAX_NAME}")
            source = self.resolve(name) if name is not None else self.first.key
            loaded = await asyncio.get_running_loop().run_in_executor(self.pool, self._load, source)
            level = float(request.query.get("level", "nan"))
            if not math.isfinite(level):
                raise ParameterError("invalid parameter `level`: give the iso level, a finite number")
            data = await asyncio.get_running_loop().run_in_executor(self.pool, frames.mesh_ply, loaded, level)
        except Exception as e:  # every failure is the client's one-line answer, never a 500
            return web.Response(status=400, text=f"voxray: {_one_line(e)}\n")
        return web.Response(body=data, content_type="application/octet-stream",
                            headers={"Content-Disposition": 'attachment; filename="isosurface.ply"'})

    # -- WebSocket ---------------------------------------------------------------------------

    async def websocket(self, request):
        from aiohttp import WSMsgType, web

        ws = web.WebSocketResponse(max_msg_size=TRANSPORT_LIMIT, heartbeat=30)
        await ws.prepare(request)
        session = Session(self, ws)
        self.sessions.add(session)
        workers = [asyncio.create_task(session.worker(kind)) for kind in Session.KINDS]
        try:
            await session.send_json(self.first.info)
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    await session.receive(msg.data)
                elif msg.type == WSMsgType.BINARY:
                    await session.send_json({"type": "error", "message": "binary messages are not understood"})
                elif msg.type == WSMsgType.ERROR:
                    break
        finally:
            # The client left: its renders stop, and nothing more is sent.
            session.cancel_all()
            self.sessions.discard(session)
            for w in workers:
                w.cancel()
        return ws


class Session:
    """One browser tab: its volume, and the latest pending request of each kind."""

    KINDS = ("render", "slice:z", "slice:y", "slice:x", "pick", "roi")

    def __init__(self, viewer: Viewer, ws) -> None:
        self.viewer, self.ws = viewer, ws
        self.lock = asyncio.Lock()  # a frame's metadata and bytes go out together
        self.loaded = viewer.first
        # The layers this client added: key -> volume or label table (only these are drawn).
        self.layer_volumes: dict = {}
        self.pending: dict[str, dict | None] = {k: None for k in self.KINDS}
        self.wake = {k: asyncio.Event() for k in self.KINDS}
        # The running render of each kind, cancelled when a newer request of its kind arrives.
        self.running: dict[str, object] = {}

    def cancel_all(self) -> None:
        for cancel in list(self.running.values()):
            cancel.cancel()

    async def send_json(self, obj: dict) -> None:
        async with self.lock:
            if not self.ws.closed:
                try:
                    await self.ws.send_str(json.dumps(obj, default=float))
                except (ConnectionError, RuntimeError):
                    pass  # the client left mid-frame: nothing to do

    async def send_pair(self, meta: dict, data: bytes) -> None:
        async with self.lock:
            if not self.ws.closed:
                try:
                    await self.ws.send_str(json.dumps(meta, default=float))
                    await self.ws.send_bytes(data)
                except (ConnectionError, RuntimeError):
                    pass

    async def receive(self, text: str) -> None:
        if len(text) > MAX_MESSAGE:
            await self.send_json({"type": "error", "message": f"message of {len(text)} bytes is over the limit of "
                                                              f"{MAX_MESSAGE}"})
            return
        try:
            msg = json.loads(text)
            if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
                raise ValueError("a message is a JSON object with a \"type\"")
        except ValueError as e:
            await self.send_json({"type": "error", "message": f"malformed message: {e}"})
            return
        kind = msg["type"]
        if kind == "slice":
            kind = f"slice:{msg.get('axis')}"
            if kind not in self.KINDS:
                await self.send_json({"type": "error", "id": msg.get("id"),
                                      "message": f"invalid parameter `axis`: must be z, y or x, got {msg.get('axis')!r}"})
                return
        if kind in self.KINDS:
            self.pending[kind] = msg  # latest wins
            if kind in self.running and kind not in ("pick", "roi"):
                self.running[kind].cancel()  # a newer frame makes the one being rendered moot
            self.wake[kind].set()
        elif kind == "open":
            await self._open(msg)
        elif kind == "layer":
            await self._add_layer(msg)
        elif kind == "scene":
            await self._scene(msg)
        else:
            await self.send_json({"type": "error", "id": msg.get("id"), "message": f"unknown message type {kind!r}"})

    async def _open(self, msg: dict) -> None:
        loop = asyncio.get_running_loop()
        try:
            path = msg.get("path")
            if isinstance(path, str) and len(path) > MAX_NAME:
                raise ParameterError(f"invalid parameter `path`: a name of {len(path)} characters is over the limit "
                                     f"of {MAX_NAME}")
            frame = msg.get("frame")
            # Another frame of the volume shown needs no new permission; any other path does.
            source = path if frame is not None and path == self.loaded.key else self.viewer.resolve(path)
            if frame is not None and (isinstance(frame, bool) or not isinstance(frame, int)):
                raise ParameterError(f"invalid parameter `frame`: must be a whole number, got {str(frame)[:40]!r}")
            self.loaded = await loop.run_in_executor(self.viewer.pool, self.viewer._load, source, True, frame)
        except Exception as e:  # a file that cannot be shown is the client's error line
            await self.send_json({"type": "error", "message": _one_line(e)})
            return
        if frame is None:
            self.layer_volumes = {}  # a new volume starts without the old one's layers
        await self.send_json({**self.loaded.info, "keep_view": frame is not None})

    async def _add_layer(self, msg: dict) -> None:
        loop = asyncio.get_running_loop()
        try:
            source = self.viewer.resolve(msg.get("path"))
            kind = msg.get("kind")
            table = msg.get("table") or None
            table_source = self.viewer.resolve(table) if table else None
            vol, lut = await loop.run_in_executor(self.viewer.pool, self.viewer._layer, source, kind, table_source)
            reply = await loop.run_in_executor(self.viewer.pool, frames.add_layer, source, vol, kind, lut)
        except Exception as e:
            await self.send_json({"type": "error", "id": _id(msg), "message": _one_line(e)})
            return
        self.layer_volumes[source] = vol
        if table_source:
            self.layer_volumes[table_source] = lut
            reply["table"] = table_source
        reply["id"] = _id(msg)
        await self.send_json(reply)

    async def _scene(self, msg: dict) -> None:
        try:
            scene = frames.scene_for(self.loaded, msg.get("scene") or {})
            frames._size(scene.size)
            d = scene.to_dict()
            if not d["volume"].startswith("sample:"):
                d["volume"] = os.path.abspath(d["volume"])  # the download lands anywhere
            for e in d.get("layers", []):
                for key in ("volume", "labels"):
                    if isinstance(e.get(key), str) and e[key] != "default" and not e[key].startswith("sample:"):
                        e[key] = os.path.abspath(e[key])
            reply = json.dumps({"type": "scene", "scene": d}, allow_nan=False)
        except Exception as e:
            await self.send_json({"type": "error", "message": _one_line(e)})
            return
        async with self.lock:
            if not self.ws.closed:
                try:
                    await self.ws.send_str(reply)
                except (ConnectionError, RuntimeError):
                    pass

    async def worker(self, kind: str) -> None:
        loop = asyncio.get_running_loop()
        while not self.ws.closed:
            await self.wake[kind].wait()
            self.wake[kind].clear()
            msg, self.pending[kind] = self.pending[kind], None
            if msg is None:
                continue
            from voxray.cancel import Cancel

            cancel = self.running[kind] = Cancel()
            try:
                meta, data = await loop.run_in_executor(
                    self.viewer.pool, frames.handle, self.loaded, msg, self.viewer.threads, cancel,
                    self.layer_volumes)
                if data is None:
                    await self.send_json(meta)
                else:
                    await self.send_pair(meta, data)
            except CancelledError:
                pass  # a newer request of this kind took its place, or the client left
            except Exception as e:  # every request gets its answer, and the connection lives on
                await self.send_json({"type": "error", "id": _id(msg), "request": kind, "message": _one_line(e)})
            finally:
                if self.running.get(kind) is cancel:
                    del self.running[kind]


def _one_line(e: Exception) -> str:
    """An exception as one line of a client's answer, never longer than a few hundred
    characters."""
    text = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    if not isinstance(e, VoxrayError):
        text = f"{type(e).__name__}: {text}"
    return text if len(text) <= 300 else text[:297] + "..."


def _id(msg: dict):
    i = msg.get("id")
    return i if isinstance(i, (int, str)) and len(str(i)) <= 64 else None


def serve(source: str, root: Path, host: str = "127.0.0.1", port: int = 0, open_browser: bool = True,
          threads: int | None = None, token: str | None = None, announce=print, idle_timeout: float = 20.0) -> None:
    """Run the viewer until interrupted (Ctrl-C stops it cleanly, cancelling the renders that
    run). A connection that sends nothing for ``idle_timeout`` seconds (one that never finishes
    its request, say) is closed."""
    from aiohttp import web

    viewer = Viewer(source, root, token=token, threads=threads, host=host)

    async def main() -> None:
        runner = web.AppRunner(viewer.app(), handle_signals=True, keepalive_timeout=idle_timeout)
        await runner.setup()
        site = web.TCPSite(runner, host, port)
        await site.start()
        bound = site._server.sockets[0].getsockname()[1]  # the port, when 0 asked for any
        shown = host if host not in ("0.0.0.0", "::") else "127.0.0.1"
        url = f"http://{shown}:{bound}/?token={viewer.token}"
        announce(f"voxray viewer: {url}", flush=True)
        if open_browser:
            import webbrowser

            webbrowser.open(url)
        try:
            await asyncio.Event().wait()
        finally:
            await runner.cleanup()

    try:
        asyncio.run(main())
    except (KeyboardInterrupt, web.GracefulExit):  # Ctrl-C or SIGTERM
        pass
    announce("voxray viewer: stopped")
