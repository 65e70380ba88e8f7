"""``micromacro view RESULT.npz [--html OUT.html] [--port P] [--magnify K]`` and the notebook
API behind it: :func:`view_result`, :func:`show`."""

from __future__ import annotations

import contextlib
import errno
import io
import os
import queue
import socket
import subprocess
import sys
import threading
import time
import warnings as _warnings

from .backend import meshcat
from .errors import ViewerError
from .export import export_html
from .scene import ViewerScene, build_scene

SERVER_START_TIMEOUT = 30.0  # [s]


def view_result(
    result_path: str | os.PathLike[str],
    html: str | os.PathLike[str] | None = None,
    port: int | None = None,
    magnify: float | None = None,
) -> int:
    """The ``view`` command. With ``html``: write the self-contained page and return. Without:
    start a meshcat server (on ``port``, or the first free port from 7000), print its URL and
    serve until Ctrl-C. Returns the exit status (0). Errors are :class:`MicromacroError`
    subclasses, printed by the command line as one line."""
    if html is None and port is not None:
        check_port(port)
    with _warnings.catch_warnings():
        _warnings.simplefilter("ignore")  # reported below, one line each
        scene = build_scene(result_path, magnify)
    for w in scene.warnings:
        print(f"micromacro view: warning: {w}", file=sys.stderr)
    if html is not None:
        out = export_html(scene, html)
        print(f"wrote {out} ({scene.name}, {scene.label}, {scene.duration:.1f} s)")
        return 0
    server = Server(port)
    try:  # Ctrl-C at any point from here on (even right after the URL is printed) stops cleanly
        vis = server.visualizer()
        scene.send_to(vis)
        print(
            f"micromacro view: {result_path} ({scene.label}) at {server.web_url} - press Ctrl-C to stop",
            flush=True,
        )
        server.wait()
    except KeyboardInterrupt:
        print("micromacro view: stopped", file=sys.stderr)
    finally:
        server.close()
    return 0


def check_port(port: int) -> None:
    """Raise :class:`ViewerError` when ``port`` is not a valid, free TCP port."""
    if not 0 < int(port) < 65536:
        raise ViewerError(f"port {port} is not a valid TCP port (1-65535)", port=port)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("", int(port)))
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                raise ViewerError(
                    f"port {port} is in use: choose another --port, or omit --port to take a free one", port=port
                ) from None
            raise ViewerError(f"cannot listen on port {port}: {e.strerror or e}", port=port) from None


class Server:
    """A meshcat server in a child process (:mod:`micromacro.viz.server`), in its own session
    so that Ctrl-C reaches only this process, which then stops the child."""

    def __init__(self, port: int | None = None) -> None:
        self.port = port
        cmd = [sys.executable, "-u", "-m", "micromacro.viz.server"]
        if port is not None:
            cmd += ["--port", str(int(port))]
        self.proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            text=True,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        # one thread reads the server's output for its whole life (it never blocks on a full pipe)
        threading.Thread(target=self._read, daemon=True).start()
        info: dict[str, str] = {}
        deadline = time.monotonic() + SERVER_START_TIMEOUT
        while not ("zmq_url" in info and "web_url" in info):
            try:
                line = self.lines.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue.Empty:
                self.close()
                raise ViewerError(
                    f"the meshcat server did not start within {SERVER_START_TIMEOUT:.0f} s", port=port
                ) from None
            if line is None:
                self.close()
                raise ViewerError(f"the meshcat server exited before it was ready (port {port or 'auto'})", port=port)
            key, _, value = line.strip().partition("=")
            if key == "error":
                self.close()
                hint = ": choose another --port, or omit --port to take a free one" if "in use" in value else ""
                raise ViewerError(value + hint, port=port)
            info[key] = value
        self.zmq_url, self.web_url = info["zmq_url"], info["web_url"]

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line)
        self.lines.put(None)  # type: ignore[arg-type]

    def visualizer(self) -> meshcat.Visualizer:
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its own banner
            return meshcat.Visualizer(zmq_url=self.zmq_url)

    def wait(self) -> None:
        while self.proc.poll() is None:
            time.sleep(0.25)
        raise ViewerError(
            f"the meshcat server stopped unexpectedly (exit status {self.proc.returncode})", port=self.port
        )

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def show(
    result: object,
    magnify: float | None = None,
    vis: meshcat.Visualizer | None = None,
    **options: object,
) -> meshcat.Visualizer:
    """Animate ``result`` (a result, its path or a :class:`ViewerScene`) in a meshcat
    visualizer and return it (in a notebook: ``show(r).jupyter_cell()``, or open ``.url()``).
    Without ``vis`` meshcat starts its own server. ``options`` go to :func:`build_scene`."""
    scene = result if isinstance(result, ViewerScene) else build_scene(result, magnify, **options)  # type: ignore[arg-type]
    if vis is None:
        vis = meshcat.Visualizer()
    return scene.send_to(vis)
