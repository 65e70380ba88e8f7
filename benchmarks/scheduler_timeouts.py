"""How long ``micromacro sweep --scheduler ADDRESS --timeout T`` takes to give up on a scheduler
that cannot be used (run on demand; the tests check the one-line errors and exit codes, this
measures the time against the timeout):

    python benchmarks/scheduler_timeouts.py [--timeout 2]

Cases: a port where nothing listens, a server that accepts and never answers (it used to hold
the command indefinitely), and an address that is not a scheduler's. Each runs in a new
interpreter with the command's libraries imported before the clock starts; printed: the seconds
in the command, the whole process's, and the command's time over the timeout (expected below
about 2: one attempt of the timeout and the closing of the half-built client).
"""

from __future__ import annotations

import argparse
import contextlib
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator

CODE = (
    "import sys, time; from micromacro import cli; "
    "import distributed, micromacro.studies.sweep, micromacro.studies.scenarios; t = time.monotonic(); "
    "status = cli.main({argv!r}); print(time.monotonic() - t); sys.exit(status)"
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def silent_server() -> Iterator[int]:
    """A TCP server that accepts every connection and never answers: its port."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    server.settimeout(0.2)
    held: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:
        while not stop.is_set():
            with contextlib.suppress(OSError):
                held.append(server.accept()[0])

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    try:
        yield int(server.getsockname()[1])
    finally:
        stop.set()
        thread.join(5)
        for s in [*held, server]:
            s.close()


def timed(address: str, timeout: float, workdir: str) -> tuple[int, float, float]:
    """(exit status, seconds in the command, seconds of the whole process)."""
    argv = ["sweep", "fig3a", "--vary", "kp=50:100:2", "--out", f"{workdir}/o", "--scheduler", address]
    argv += ["--timeout", f"{timeout:g}"]
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-c", CODE.format(argv=argv)], capture_output=True, text=True, timeout=300)
    wall = time.monotonic() - start
    words = done.stdout.split()
    return done.returncode, float(words[-1]) if words else float("nan"), wall


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--timeout", type=float, default=2.0, help="the --timeout given to the command [s]")
    timeout = p.parse_args().timeout
    print(f"--timeout {timeout:g} s; seconds in the command, of the whole process, command / timeout")
    with tempfile.TemporaryDirectory() as workdir, contextlib.ExitStack() as stack:
        cases = {
            "nothing listens": f"tcp://127.0.0.1:{free_port()}",
            "silent server": f"tcp://127.0.0.1:{stack.enter_context(silent_server())}",
            "not an address": "http://127.0.0.1:8786",
        }
        for name, address in cases.items():
            status, inside, wall = timed(address, timeout, workdir)
            print(f"  {name:16s} exit {status}  {inside:6.2f} s  {wall:6.2f} s  {inside / timeout:5.2f}")


if __name__ == "__main__":
    main()
