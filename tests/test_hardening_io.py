"""Issue 16, the command line's input and output: the viewer's server listens on this machine
only and ends with its command; every output path is checked before any work starts; a bad
Dask scheduler is one line within one timeout; a bad seed is one line.

Bad input is one line on stderr (``micromacro CMD: error: ...``), no traceback, exit status 2.
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import re
import shutil
import signal
import socket
import stat
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import PAPER_URDF, REPO

import micromacro as mm
from micromacro import cli
from micromacro.exceptions import ParameterError, SweepError
from micromacro.files import check_output_dir, check_output_file

NOBODY = 65534  # the unprivileged user the read-only tests run as when the tests run as root
STOP_WITHIN = 5.0  # [s] for the viewer's server to be gone after its command is stopped


def one_line_error(command: str, err: str) -> str:
    """The one error line of ``micromacro COMMAND`` (no traceback, nothing else)."""
    text = err.strip()
    assert "Traceback" not in text and "Exception ignored" not in text, err
    assert text.count("\n") == 0, err
    assert text.startswith(f"micromacro {command}: error: "), err
    return text


def cli_error(argv: list[str], capsys) -> str:
    """Run the CLI in this process expecting bad input: exit status 2 and one line on stderr."""
    assert cli.main(argv) == 2
    return one_line_error(argv[0], capsys.readouterr().err)


def free_port() -> int:
    """A TCP port where nothing listens (as far as one can know)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def short_result(tmp_path_factory) -> Path:
    """fig3a for 0.5 s, saved as .npz + .json."""
    from micromacro.simulation.integrate import simulate
    from micromacro.studies.scenarios import Scenario

    plant, _, controller = Scenario.load("fig3a").build()
    return simulate(plant, controller, t_final=0.5).save(tmp_path_factory.mktemp("io") / "short.npz")


@pytest.fixture
def no_work(monkeypatch):
    """Every command's work, replaced by a failure: a test passes only if it is never reached."""
    import micromacro.model.robot as robot_module
    import micromacro.studies.scenarios as scenarios
    import micromacro.studies.sweep as sweep_package

    def work(*args, **kwargs):
        raise AssertionError("the work started before the output was checked")

    monkeypatch.setattr(scenarios, "run", work)  # reproduce
    monkeypatch.setattr(sweep_package, "sweep", work)  # sweep
    monkeypatch.setattr(robot_module, "load_robot", work)  # expand, flexify


# ============================================================================ 1. the viewer's server
def _hex_address(text: str) -> str:
    """An address of /proc/net/tcp{,6} (hex, 32-bit words in host order) as text."""
    raw = bytes.fromhex(text)
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4)) if sys.byteorder == "little" else raw
    return str(ipaddress.ip_address(words))


def listeners(port: int) -> list[tuple[str, int]]:
    """(local address, socket inode) of every TCP socket listening on ``port`` (/proc/net)."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with contextlib.suppress(FileNotFoundError), open(table) as f:
            for line in f.readlines()[1:]:
                fields = line.split()
                address, port_hex = fields[1].split(":")
                if fields[3] == "0A" and int(port_hex, 16) == port:  # 0A: LISTEN
                    out.append((_hex_address(address), int(fields[9])))
    return out


def listening_sockets_of(pid: int) -> list[str]:
    """The local addresses of every listening TCP socket of the process ``pid``."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        with contextlib.suppress(OSError):
            m = re.fullmatch(r"socket:\[(\d+)\]", os.readlink(fd))
            if m:
                inodes.add(int(m.group(1)))
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with contextlib.suppress(FileNotFoundError), open(table) as f:
            for line in f.readlines()[1:]:
                fields = line.split()
                if fields[3] == "0A" and int(fields[9]) in inodes:
                    address, port_hex = fields[1].split(":")
                    out.append(f"{_hex_address(address)}:{int(port_hex, 16)}")
    return out


def children_of(pid: int) -> list[int]:
    out = []
    for stat_file in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError):
            fields = stat_file.read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == pid:  # the field after the state: the parent's pid
                out.append(int(stat_file.parent.name))
    return out


def external_addresses() -> list[str]:
    """This machine's IPv4 addresses other than loopback (``ip -4 addr``, the host name's)."""
    found: set[str] = set()
    with contextlib.suppress(OSError):
        found |= {str(info[4][0]) for info in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)}
    if shutil.which("ip"):
        text = subprocess.run(["ip", "-4", "-o", "addr"], capture_output=True, text=True, check=False).stdout
        found |= set(re.findall(r"inet (\d+\.\d+\.\d+\.\d+)/", text))
    return sorted(a for a in found if not ipaddress.ip_address(a).is_loopback)


def can_connect(address: str, port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(2.0)
        try:
            s.connect((address, port))
        except OSError:
            return False
        return True


def gone_within(port: int, seconds: float) -> bool:
    """True once nothing listens on ``port`` (polled, at most ``seconds``)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if not listeners(port) and not can_connect("127.0.0.1", port):
            return True
        time.sleep(0.1)
    return False


@contextlib.contextmanager
def served(result: Path, *options: str) -> Iterator[tuple[subprocess.Popen, int, str]]:
    """``micromacro view RESULT --port P OPTIONS`` in its own session: (process, P, its URL)."""
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "micromacro", "view", str(result), "--port", str(port), *options],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    servers: list[int] = []
    try:
        line = proc.stdout.readline()  # the command gives up by itself within its start timeout
        url = re.search(r"at (http://\S+) - press Ctrl-C", line)
        assert url, line + proc.stderr.read()
        servers += children_of(proc.pid)  # known now: an orphan has another parent
        yield proc, port, url.group(1)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in servers:  # a test that failed may have left its server: not the next test's problem
            with contextlib.suppress(OSError):
                if b"micromacro.viz.server" in Path(f"/proc/{pid}/cmdline").read_bytes():  # still that one
                    os.kill(pid, signal.SIGKILL)


needs_proc = pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="reads the sockets in /proc/net (Linux)")


@pytest.mark.slow  # waits on a timeout or a subprocess (seconds): the slow tier
@needs_proc
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_viewer_listens_on_this_machine_only_and_stops_with_its_command(short_result, sig):
    """By default the page is served on 127.0.0.1 only (the printed URL is the bound address),
    and SIGTERM or SIGHUP to the command (a kill, a closed terminal) stops its server too."""
    with served(short_result) as (proc, port, url):
        assert url == f"http://127.0.0.1:{port}/static/"
        assert [a for a, _ in listeners(port)] == ["127.0.0.1"]  # not 0.0.0.0, nor [::]
        assert can_connect("127.0.0.1", port)
        for address in external_addresses():
            assert not can_connect(address, port), address
        servers = children_of(proc.pid)
        assert len(servers) == 1
        # every socket the server listens on, its ZeroMQ one too, is on the loopback interface
        sockets = listening_sockets_of(servers[0])
        assert f"127.0.0.1:{port}" in sockets and all(s.startswith("127.0.0.1:") for s in sockets), sockets
        proc.send_signal(sig)
        assert gone_within(port, STOP_WITHIN)
        assert proc.wait(timeout=STOP_WITHIN) == 128 + sig
        assert f"stopped ({sig.name})" in proc.stderr.read()
        assert not children_of(proc.pid)


@pytest.mark.slow  # waits on a timeout or a subprocess (seconds): the slow tier
@needs_proc
def test_viewer_server_ends_when_its_command_dies(short_result):
    """A command killed outright (SIGKILL: no handler runs) still takes its server with it."""
    with served(short_result) as (proc, port, _):
        assert listeners(port)
        proc.kill()
        proc.wait()
        assert gone_within(port, STOP_WITHIN)


@needs_proc
def test_viewer_host_is_an_opt_in_with_a_note(short_result):
    """``--host 0.0.0.0`` serves on every interface, says so, and prints the bound address."""
    with served(short_result, "--host", "0.0.0.0") as (proc, port, url):
        assert url == f"http://0.0.0.0:{port}/static/"
        assert [a for a, _ in listeners(port)] == ["0.0.0.0"]
        for address in external_addresses():
            assert can_connect(address, port), address
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=STOP_WITHIN) == 128 + signal.SIGTERM
        err = proc.stderr.read()
        assert "note: serving on 0.0.0.0: the page is visible to others on the network" in err, err


@pytest.mark.parametrize(
    ("host", "expected"),
    [("no-such-host.invalid", "is not an address"), ("192.0.2.254", "is not an address of this machine")],
)
def test_bad_host_is_one_line(short_result, capsys, host, expected):
    if host in external_addresses():
        pytest.skip(f"{host} is this machine's")
    err = cli_error(["view", str(short_result), "--host", host], capsys)
    assert expected in err and "127.0.0.1" in err


# ============================================================================ 2. output paths
def test_helpers_refuse_with_the_offending_path(tmp_path):
    """The one helper every command uses: the error names the option and the path."""
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    with pytest.raises(ParameterError, match=r"--out .*a_file is a file, not a directory") as e:
        check_output_dir(a_file, "--out")
    assert e.value.name == "--out" and e.value.value == str(a_file)
    with pytest.raises(ParameterError, match=r"a_file is a file, not a directory; choose another path"):
        check_output_dir(a_file / "sub" / "dir", "--out")
    assert check_output_dir(tmp_path / "new" / "dir", "--out") == tmp_path / "new" / "dir"
    assert not (tmp_path / "new").exists()  # nothing created
    with pytest.raises(ParameterError, match=r"-o .* is a directory; give the name of a file"):
        check_output_file(tmp_path, "-o")
    with pytest.raises(ParameterError, match=r"-o .*a_file exists; give --force to replace it"):
        check_output_file(a_file, "-o")
    assert check_output_file(a_file, "-o", force=True) == a_file
    link = tmp_path / "link"
    link.symlink_to(a_file)
    for out in (a_file, link):  # the source itself, or another name of it
        with pytest.raises(ParameterError, match=r"is the input file; .*even with --force"):
            check_output_file(out, "-o", force=True, source=a_file)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "link"]  # no probe left behind


def test_directory_outputs_that_are_files(tmp_path, capsys, no_work):
    """``reproduce --out`` and ``sweep --out`` onto a file (or under one): one line, before the
    first case or point runs (the work is replaced by a failure here)."""
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for out in (a_file, a_file / "sub"):
        err = cli_error(["reproduce", "fig3a", "--out", str(out)], capsys)
        assert "is a file, not a directory" in err
        err = cli_error(["sweep", "fig3a", "--vary", "kp=50:100:2", "--out", str(out)], capsys)
        assert "is a file, not a directory" in err
    assert a_file.read_text() == "x"


def test_the_sweep_library_checks_its_output_before_any_point(tmp_path):
    """``micromacro.sweep(out=...)`` refuses a file before it touches the cluster (a client
    that is not one would fail on first use)."""
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    with pytest.raises(SweepError, match="is a file, not a directory") as e:
        mm.sweep("fig3a", ["kp=50:100:2"], client=object(), out=a_file / "sub")
    assert e.value.out == str(a_file / "sub") and e.value.argument == "--out"


@pytest.mark.parametrize(
    "command",
    [
        ["expand", str(PAPER_URDF)],
        ["flexify", str(PAPER_URDF), "--link", "link1", "--EI", "30"],
        ["view", "RESULT", "--html"],
    ],
    ids=["expand", "flexify", "view"],
)
def test_file_outputs(tmp_path, capsys, no_work, short_result, command):
    """``-o`` / ``--html``: a directory is refused, an existing file is kept unless ``--force``
    (then replaced), and the input file is never overwritten, even with ``--force``."""
    argv = [str(short_result) if a == "RESULT" else a for a in command]
    option = "--html" if argv[0] == "view" else "-o"
    if option == "-o":
        argv.append("-o")
    err = cli_error([*argv, str(tmp_path)], capsys)
    assert f"{option} {tmp_path} is a directory" in err
    existing = tmp_path / "existing.out"
    existing.write_text("keep me")
    err = cli_error([*argv, str(existing)], capsys)
    assert f"{option} {existing} exists; give --force to replace it" in err
    assert existing.read_text() == "keep me"
    # the source: the URDF (expand, flexify) or the result file (view), also under another name
    source = Path(argv[1])
    copy = tmp_path / f"source{source.suffix}"
    shutil.copy(source, copy)
    if source.with_suffix(".json").exists():
        shutil.copy(source.with_suffix(".json"), copy.with_suffix(".json"))
    alias = tmp_path / f"alias{source.suffix}"
    alias.symlink_to(copy)
    before = copy.read_bytes()
    for out in (copy, alias):
        err = cli_error([argv[0], str(copy), *argv[2:], str(out), "--force"], capsys)
        assert "is the input file" in err and "even with --force" in err
    assert copy.read_bytes() == before


@pytest.mark.parametrize("command", ["expand", "flexify", "view"])
def test_force_replaces_an_existing_file(tmp_path, capsys, short_result, command):
    out = tmp_path / "out.txt"
    out.write_text("old")
    argv = {
        "expand": ["expand", str(PAPER_URDF), "--segments", "4", "-o", str(out)],
        "flexify": ["flexify", str(PAPER_URDF), "--link", "link1", "--EI", "30", "-o", str(out)],
        "view": ["view", str(short_result), "--html", str(out)],
    }[command]
    assert cli.main([*argv, "--force"]) == 0, capsys.readouterr().err
    assert out.read_text() != "old" and out.stat().st_size > 1000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]  # no temporary left


@pytest.fixture
def readonly_dir() -> Iterator[Path]:
    """A directory nobody may write (mode 0555) in a directory anybody may read."""
    base = Path(tempfile.mkdtemp(prefix="micromacro-readonly-"))
    base.chmod(0o755)
    ro = base / "ro"
    ro.mkdir()
    ro.chmod(stat.S_IRUSR | stat.S_IXUSR | stat.S_IRGRP | stat.S_IXGRP | stat.S_IROTH | stat.S_IXOTH)
    try:
        yield ro
    finally:
        ro.chmod(0o755)
        shutil.rmtree(base)


# the modules the commands import when they run: loaded before the privileges are dropped (the
# interpreter's own files may be where an unprivileged user cannot read them, e.g. under /root)
_PRELOAD = (
    "tqdm, micromacro.results.plots, micromacro.studies.scenarios, micromacro.studies.sweep, "
    "micromacro.files, micromacro.model.robot, micromacro.model.frames, micromacro.model.urdf, "
    "micromacro.cli.sources, micromacro.viz.command, micromacro.viz.cli"
)


def run_unprivileged(argv: list[str]) -> subprocess.CompletedProcess[str]:
    """``micromacro ARGV`` in a new interpreter, as an unprivileged user (when the tests run as
    root, which may write anywhere, it drops to nobody once the commands' modules are loaded),
    with every command's work replaced by a failure."""
    code = textwrap.dedent(f"""
        import os, sys
        import {_PRELOAD}
        from micromacro import cli

        def work(*args, **kwargs):
            raise AssertionError("the work started before the output was checked")

        micromacro.studies.scenarios.run = work
        micromacro.studies.sweep.sweep = work
        micromacro.model.robot.load_robot = work
        if os.geteuid() == 0:
            os.setgroups([])
            os.setgid({NOBODY})
            os.setuid({NOBODY})
        sys.exit(cli.main({argv!r}))
    """)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=300)


@pytest.mark.parametrize(
    "argv",
    [
        ["reproduce", "fig3a", "--out", "{ro}"],
        ["reproduce", "fig3a", "--out", "{ro}/new"],
        ["sweep", "fig3a", "--vary", "kp=50:100:2", "--out", "{ro}/new"],
        ["expand", str(PAPER_URDF), "-o", "{ro}/x.urdf"],
        ["flexify", str(PAPER_URDF), "--link", "link1", "--EI", "30", "-o", "{ro}/x.urdf"],
        ["view", "{result}", "--html", "{ro}/x.html"],
    ],
    ids=["reproduce", "reproduce-new", "sweep", "expand", "flexify", "view"],
)
def test_read_only_output_is_one_line_before_any_work(readonly_dir, short_result, argv):
    result = readonly_dir.parent / "short.npz"  # where the unprivileged user can read it
    if not result.exists():
        shutil.copy(short_result, result)
        shutil.copy(short_result.with_suffix(".json"), result.with_suffix(".json"))
        result.chmod(0o644)
        result.with_suffix(".json").chmod(0o644)
    argv = [a.format(ro=readonly_dir, result=result) for a in argv]
    done = run_unprivileged(argv)
    assert done.returncode == 2, done.stderr
    err = one_line_error(argv[0], done.stderr)
    assert f"cannot write in {readonly_dir} (Permission denied)" in err or (
        f"{readonly_dir}: cannot write (Permission denied)" in err
    ), err
    assert list(readonly_dir.iterdir()) == []


# ============================================================================ 3. Dask scheduler errors
SCHEDULER_TIMEOUT = 2.0  # [s]


@contextlib.contextmanager
def silent_server() -> Iterator[int]:
    """A TCP server that accepts every connection and never says anything: its port."""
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


def run_sweep_cli(argv: list[str], tmp_path: Path) -> tuple[subprocess.CompletedProcess[str], float]:
    """``micromacro sweep ARGV`` in a new interpreter (what it prints when it exits is seen too):
    (the process, the seconds spent in the command itself, its imports done beforehand)."""
    code = (
        "import sys, time; from micromacro import cli; "
        # the libraries the command loads first, imported before the clock starts: what is timed is
        # the command's own work (on a loaded machine these imports alone can take seconds)
        "import distributed, micromacro.studies.sweep, micromacro.studies.scenarios; t = time.monotonic(); "
        f"status = cli.main({argv!r}); print(time.monotonic() - t); sys.exit(status)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    return done, float(done.stdout.split()[-1]) if done.stdout.split() else float("nan")


@pytest.mark.slow  # waits on a timeout or a subprocess (seconds): the slow tier
@pytest.mark.parametrize("endpoint", ["nothing-listens", "silent-server"])
def test_unreachable_scheduler_is_one_line_within_one_timeout(tmp_path, endpoint):
    """A port where nothing listens, or a server that accepts and never answers: one line (no
    trailing ``Exception ignored in Client.__del__``), exit status 2, given up (a silent server
    used to hold it indefinitely: the subprocess's own timeout guards against that here; how long
    it takes against the timeout is measured by ``benchmarks/scheduler_timeouts.py``)."""
    with contextlib.ExitStack() as stack:
        port = free_port() if endpoint == "nothing-listens" else stack.enter_context(silent_server())
        address = f"tcp://127.0.0.1:{port}"
        argv = ["sweep", "fig3a", "--vary", "kp=50:100:2", "--out", str(tmp_path / "o")]
        done, _ = run_sweep_cli([*argv, "--scheduler", address, "--timeout", f"{SCHEDULER_TIMEOUT:g}"], tmp_path)
    assert done.returncode == 2, done.stderr
    err = one_line_error("sweep", done.stderr)
    assert f"cannot reach the Dask scheduler at {address} within 2 s" in err
    if endpoint == "silent-server":
        assert "accepted the connection but did not answer as a Dask scheduler" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow  # waits on a timeout or a subprocess (seconds): the slow tier
@pytest.mark.parametrize("address", ["notanaddress", "tcp://127.0.0.1", "http://127.0.0.1:8786"])
def test_scheduler_that_is_not_an_address(tmp_path, address):
    done, _ = run_sweep_cli(
        ["sweep", "fig3a", "--vary", "kp=50:100:2", "--out", str(tmp_path / "o"), "--scheduler", address], tmp_path
    )
    assert done.returncode == 2, done.stderr
    err = one_line_error("sweep", done.stderr)
    assert f"--scheduler {address!r} is not a scheduler address; expected tcp://HOST:PORT" in err


def test_a_client_that_fails_to_start_is_closed_at_once(tmp_path):
    """The path where distributed's own Client fails (here: the address check skipped): the
    half-built client is closed at once and quietly, not in its ``__del__`` later (which waited
    twice the timeout and printed ``Exception ignored in Client.__del__`` and a traceback)."""
    code = textwrap.dedent("""
        import sys, time
        import micromacro.studies.sweep.cluster as cluster
        cluster.check_address = lambda address: "unchecked"  # straight to distributed.Client
        start = time.monotonic()
        try:
            cluster.connect("notanaddress", 2.0)
        except cluster.SweepError as e:
            print(f"micromacro sweep: error: {e}", file=sys.stderr)
        print(time.monotonic() - start)
    """)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=60)
    err = one_line_error("sweep", done.stderr)
    assert "cannot reach the Dask scheduler at notanaddress" in err  # (one_line_error: no "Exception ignored")


def test_a_dask_worker_is_not_a_scheduler():
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40
    ) as cluster:
        worker = next(iter(cluster.scheduler_info["workers"]))
        with pytest.raises(SweepError, match=r"is a Dask Worker, not a Dask scheduler") as e:
            mm.sweep("fig3a", ["kp=50:100:2"], client=worker, timeout=SCHEDULER_TIMEOUT)
    assert e.value.address == worker


# ============================================================================ 4. smaller
@pytest.mark.parametrize("seed", ["-1", str(2**32)])
def test_seed_out_of_range_is_one_line(tmp_path, capsys, no_work, seed):
    out = tmp_path / "o"
    err = cli_error(
        ["sweep", "fig3a", "--vary", "kp=50:100", "--samples", "3", "--seed", seed, "--out", str(out)], capsys
    )
    assert f"--seed must be an integer with 0 <= seed < 2**32, got {seed}" in err
    assert not out.exists()


def test_seed_checked_by_the_library(tmp_path):
    for seed in (-1, 2**32, 1.5, True):
        with pytest.raises(SweepError, match=r"0 <= seed < 2\*\*32") as e:
            mm.sweep("fig3a", {"kp": (50.0, 100.0)}, samples=3, seed=seed, client=object(), out=tmp_path / "o")
        assert e.value.argument == "--seed"
    assert not (tmp_path / "o").exists()
