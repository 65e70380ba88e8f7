"""The meshcat server process: ``python -m micromacro.viz.server [--port P]``.

meshcat's own launcher cannot choose the web port, so the viewer starts meshcat's
``ZMQWebSocketBridge`` itself. It prints ``zmq_url=...`` and ``web_url=...`` (or one
``error=...`` line when the port is taken) and serves until terminated.
"""

from __future__ import annotations

import argparse
import errno
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m micromacro.viz.server")
    parser.add_argument("--port", type=int, default=None, help="web port (default: the first free from 7000)")
    args = parser.parse_args(argv)
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    try:
        bridge = ZMQWebSocketBridge(port=args.port)
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            print(f"error=port {args.port} is in use", flush=True)
        else:
            print(f"error=cannot listen on port {args.port}: {e.strerror or e}", flush=True)
        return 3
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
