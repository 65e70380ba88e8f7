"""``micromacro view RESULT.npz [--html OUT.html [--force]] [--host H] [--port P] [--magnify K]``
and the notebook API behind it: :func:`view_result`, :func:`show`."""

from __future__ import annotations

import contextlib
import errno
import io
import ipaddress
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
import warnings as _warnings
from collections.abc import Iterator
from typing import Unpack

from micromacro.files import check_output_file

from .backend import meshcat
from .errors import ViewerError
from .export import export_html
from .scene import SceneOptions, SceneSource, ViewerScene, build_scene
from .server import DEFAULT_HOST, url_host

SERVER_START_TIMEOUT = 30.0  # [s]
SERVER_STOP_TIMEOUT = 5.0  # [s] from SIGTERM to SIGKILL of the server process
# the signals that stop a served viewer (and its server) as Ctrl-C does: kill, closed terminal
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))


def view_result(
    result_path: str | os.PathLike[str],
    html: str | os.PathLike[str] | None = None,
    port: int | None = None,
    magnify: float | None = None,
    host: str = DEFAULT_HOST,
    force: bool = False,
) -> int:
    """The ``view`` command. With ``html``: write the self-contained page and return (an
    existing ``html`` is replaced only with ``force``, the result file never). Without: start
    a meshcat server on ``host`` (default 127.0.0.1: this machine only) and ``port`` (or the
    first free port from 7000), print its URL and serve until Ctrl-C, SIGTERM or SIGHUP (the
    server process ends with this one, however it ends). Returns the exit status (0; 128 +
    the signal's number when stopped by SIGTERM or SIGHUP). Errors are :class:`MicromacroError`
    subclasses, printed by the command line as one line; the output and address are checked
    before the result is read."""
    if html is not None:
        check_output_file(html, "--html", force, source=result_path)
    else:
        check_address(host, port)
    with _warnings.catch_warnings():
        _warnings.simplefilter("ignore")  # reported below, one line each
        scene = build_scene(result_path, magnify)
    for w in scene.warnings:
        print(f"micromacro view: warning: {w}", file=sys.stderr)
    if html is not None:
        out = export_html(scene, html)
        print(f"wrote {out} ({scene.name}, {scene.label}, {scene.duration:.1f} s)")
        return 0
    status = 0
    # Ctrl-C, SIGTERM or SIGHUP at any point from here on (even while the server starts, or
    # right after the URL is printed) stops the server and this process cleanly
    with _stop_on(STOP_SIGNALS):
        server = None
        try:
            server = Server(port, host)
            vis = server.visualizer()
            scene.send_to(vis)
            if not is_loopback(host):
                print(
                    f"micromacro view: note: serving on {host}: the page is visible to others on the network "
                    f"(anyone who can reach port {server.port} of this machine)",
                    file=sys.stderr,
                    flush=True,
                )
            print(
                f"micromacro view: {result_path} ({scene.label}) at {server.web_url} - press Ctrl-C to stop",
                flush=True,
            )
            server.wait()
        except KeyboardInterrupt:
            _say("micromacro view: stopped")
        except Stopped as e:
            _say(f"micromacro view: stopped ({signal.Signals(e.signum).name})")
            status = 128 + e.signum
        finally:
            if server is not None:
                server.close()
    return status


class Stopped(BaseException):
    """Raised in the main thread by SIGTERM or SIGHUP while a viewer is served (a
    ``BaseException``, as ``KeyboardInterrupt``: no ``except Exception`` on the way swallows it)."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"stopped by signal {signum}")


@contextlib.contextmanager
def _stop_on(signals: tuple[int, ...]) -> Iterator[None]:
    """While inside: each of ``signals`` raises :class:`Stopped` (once; later ones are ignored
    while the server is being stopped), and Ctrl-C raises KeyboardInterrupt even when this process
    started with it ignored (a child inherits an ignored signal). Only in the main thread (where
    Python runs signal handlers); elsewhere nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    interrupt = signal.getsignal(signal.SIGINT)
    if not callable(interrupt):  # Ctrl-C ignored, as inherited from a parent that ignores it: the
        signal.signal(signal.SIGINT, signal.default_int_handler)  # page says "press Ctrl-C to stop"
    stopping = False

    def handler(signum: int, frame: object) -> None:
        nonlocal stopping
        if not stopping:
            stopping = True
            raise Stopped(signum)

    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        if not callable(interrupt):
            signal.signal(signal.SIGINT, interrupt)


@contextlib.contextmanager
def _signals_deferred() -> Iterator[list[int]]:
    """While inside: Ctrl-C and the stop signals only recorded (the list yielded), then raised on
    leaving as their handlers before would have (KeyboardInterrupt, :class:`Stopped`). A
    KeyboardInterrupt raised inside ``Popen.poll()`` can leave the Popen's internal waitpid lock
    taken, and the ``wait()`` of :meth:`Server.close` then blocks for ever. Blocking the signals in
    the main thread does not prevent it: the kernel then delivers them to another thread (BLAS's
    and the output reader's do not block them), and Python raises them in the main thread at its
    next bytecode all the same. Only in the main thread (elsewhere nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield []
        return
    pending: list[int] = []

    def record(signum: int, frame: object) -> None:
        pending.append(signum)

    # only the signals Python handles (KeyboardInterrupt, _stop_on's): one ignored stays ignored
    previous = {s: h for s in (signal.SIGINT, *STOP_SIGNALS) if callable(h := signal.getsignal(s))}
    for s in previous:
        signal.signal(s, record)
    try:
        yield pending
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    if pending:
        previous[pending[0]](pending[0], None)  # raises: KeyboardInterrupt, or Stopped from _stop_on


def _say(text: str) -> None:
    with contextlib.suppress(OSError):  # after SIGHUP the terminal may be gone
        print(text, file=sys.stderr, flush=True)


def is_loopback(host: str) -> bool:
    """True when ``host`` names only this machine's loopback addresses (127.0.0.0/8, ::1)."""
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except (OSError, UnicodeError):
        return False
    return bool(infos) and all(ipaddress.ip_address(str(i[4][0]).split("%")[0]).is_loopback for i in infos)


def check_address(host: str = DEFAULT_HOST, port: int | None = None) -> None:
    """Raise :class:`ViewerError` unless the web server can listen on ``host`` (an address of
    this machine) and ``port`` (a valid, free TCP port; None: any)."""
    if port is not None and not 0 < int(port) < 65536:
        raise ViewerError(f"port {port} is not a valid TCP port (1-65535)", port=port)
    try:
        infos = socket.getaddrinfo(host, int(port or 0), type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (OSError, UnicodeError) as e:
        raise ViewerError(
            f"--host {host!r} is not an address ({getattr(e, 'strerror', None) or e}); give an address of this "
            f"machine, e.g. {DEFAULT_HOST} (the default: this machine only) or 0.0.0.0 (every interface)",
            port=port,
        ) from None
    for family, kind, proto, _, address in infos:
        with socket.socket(family, kind, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(address)
            except OSError as e:
                if e.errno == errno.EADDRINUSE:
                    raise ViewerError(
                        f"port {port} is in use: choose another --port, or omit --port to take a free one", port=port
                    ) from None
                if e.errno == errno.EADDRNOTAVAIL:
                    raise ViewerError(
                        f"--host {host}: {address[0]} is not an address of this machine; give one of its addresses, "
                        f"e.g. {DEFAULT_HOST} (the default: this machine only) or 0.0.0.0 (every interface)",
                        port=port,
                    ) from None
                where = f"port {port}" if port is not None else "a port"
                raise ViewerError(f"cannot listen on {url_host(host)} {where}: {e.strerror or e}", port=port) from None


def check_port(port: int, host: str = DEFAULT_HOST) -> None:
    """Raise :class:`ViewerError` when ``port`` is not a valid, free TCP port on ``host``."""
    check_address(host, port)


class Server:
    """A meshcat server in a child process (:mod:`micromacro.viz.server`) listening on ``host``
    only, in its own session so that Ctrl-C reaches only this process, which then stops the
    child. The child also ends by itself when this process ends (``--parent``)."""

    def __init__(self, port: int | None = None, host: str = DEFAULT_HOST) -> None:
        self.host = host
        cmd = [sys.executable, "-u", "-m", "micromacro.viz.server", "--host", host, "--parent", str(os.getpid())]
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
        try:
            self.zmq_url, self.web_url = self._start(port)
        except BaseException:  # an error, Ctrl-C or a stop signal while it starts: no server left
            self.close()
            raise
        self.port = int(self.web_url.rsplit(":", 1)[1].split("/", 1)[0])

    def _start(self, port: int | None) -> tuple[str, str]:
        self.lines: queue.Queue[str | None] = queue.Queue()
        # one thread reads the server's output for its whole life (it never blocks on a full pipe)
        threading.Thread(target=self._read, daemon=True).start()
        info: dict[str, str] = {}
        deadline = time.monotonic() + SERVER_START_TIMEOUT
        while not ("zmq_url" in info and "web_url" in info):
            try:
                line = self.lines.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue.Empty:
                raise ViewerError(
                    f"the meshcat server did not start within {SERVER_START_TIMEOUT:.0f} s", port=port
                ) from None
            if line is None:
                raise ViewerError(f"the meshcat server exited before it was ready (port {port or 'auto'})", port=port)
            key, _, value = line.strip().partition("=")
            if key == "error":
                hint = ": choose another --port, or omit --port to take a free one" if "in use" in value else ""
                raise ViewerError(value + hint, port=port)
            info[key] = value
        return info["zmq_url"], info["web_url"]

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line)
        self.lines.put(None)

    def visualizer(self) -> meshcat.Visualizer:
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its own banner
            return meshcat.Visualizer(zmq_url=self.zmq_url)

    def wait(self) -> None:
        with _signals_deferred() as stop:  # see there: a stop inside poll() would leave close() hanging
            while not stop and self.proc.poll() is None:
                time.sleep(0.25)
        raise ViewerError(
            f"the meshcat server stopped unexpectedly (exit status {self.proc.returncode})", port=self.port
        )

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=SERVER_STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def show(
    result: ViewerScene | SceneSource,
    magnify: float | None = None,
    vis: meshcat.Visualizer | None = None,
    **options: Unpack[SceneOptions],
) -> meshcat.Visualizer:
    """Animate ``result`` (a result, its path or a :class:`ViewerScene`) in a meshcat
    visualizer and return it (in a notebook: ``show(r).jupyter_cell()``, or open ``.url()``).
    Without ``vis`` meshcat starts its own server. ``options`` go to :func:`build_scene`."""
    scene = result if isinstance(result, ViewerScene) else build_scene(result, magnify, **options)
    if vis is None:
        vis = meshcat.Visualizer()
    return scene.send_to(vis)
