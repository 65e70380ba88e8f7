"""The meshcat server process: ``python -m micromacro.viz.server [--host H] [--port P] [--parent PID]``.

meshcat's own launcher can choose neither the web port nor the address, and its bridge listens
on every interface whatever its ``host``; so the viewer starts meshcat's ``ZMQWebSocketBridge``
itself, with its web server bound to ``--host`` only (default 127.0.0.1: this machine alone)
and its ZeroMQ socket always on 127.0.0.1. It prints ``zmq_url=...`` and ``web_url=...`` (the
address it is bound to), or one ``error=...`` line, and serves until terminated.

With ``--parent PID`` it ends with that process: on Linux the kernel sends it SIGTERM when the
parent dies (``prctl(PR_SET_PDEATHSIG)``), and everywhere a thread polls ``os.getppid()``
every :data:`PARENT_POLL` seconds.
"""

from __future__ import annotations

import argparse
import ctypes
import errno
import os
import signal
import sys
import threading
import time
from typing import Any

DEFAULT_HOST = "127.0.0.1"  # the web server's address: this machine only
ZMQ_HOST = "127.0.0.1"  # the command socket: only the viewer's own process talks to it
PARENT_POLL = 0.5  # [s] between two looks at the parent process
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m micromacro.viz.server")
    parser.add_argument("--host", default=DEFAULT_HOST, help=f"address of the web server (default {DEFAULT_HOST})")
    parser.add_argument("--port", type=int, default=None, help="web port (default: the first free from 7000)")
    parser.add_argument("--parent", type=int, default=None, help="end when the process PARENT ends")
    args = parser.parse_args(argv)
    if args.parent is not None:
        follow_parent(args.parent)
    try:
        bridge = make_bridge(args.host, args.port)
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            print(f"error=port {args.port} is in use", flush=True)
        else:
            print(f"error=cannot listen on {args.host} port {args.port}: {e.strerror or e}", flush=True)
        return 3
    except Exception as e:  # meshcat's "Could not find an available port", a bad address, ...
        print(f"error=cannot start the meshcat server on {args.host}: {' '.join(str(e).split())}", flush=True)
        return 3
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    return 0


def make_bridge(host: str, port: int | None) -> Any:
    """meshcat's ``ZMQWebSocketBridge`` with its web server listening on ``host`` only (meshcat
    itself listens on every interface) on ``port`` (None: the first free from 7000) and its
    ``web_url`` naming that address."""
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class BoundBridge(ZMQWebSocketBridge):
        def make_app(self) -> Any:
            app = super().make_app()
            listen = app.listen

            def listen_on_host(port: int, **kwargs: Any) -> Any:
                return listen(port, address=host, **kwargs)

            app.listen = listen_on_host
            return app

    bridge = BoundBridge(host=ZMQ_HOST, port=port)
    bridge.web_url = f"http://{url_host(host)}:{bridge.fileserver_port}/static/"
    return bridge


def url_host(host: str) -> str:
    """``host`` as written in a URL (an IPv6 address in brackets)."""
    return f"[{host}]" if ":" in host and not host.startswith("[") else host


def follow_parent(parent: int) -> None:
    """End this process (SIGTERM) when the process ``parent`` ends: the kernel's parent-death
    signal on Linux, and a thread that polls the parent's PID (every platform)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl: the polling below does it
            pass
    if os.getppid() != parent:  # the parent was gone before the signal was armed
        sys.exit(0)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="micromacro-parent-watch", daemon=True).start()


if __name__ == "__main__":
    sys.exit(main())
