"""Ray past one machine: a driver without the head's token is refused, naming the token; a local start listens on 127.0.0.1.

Every Ray process here is started in a session of its own, on 127.0.0.1, with HOME in a temporary folder (never the
user's ~/.ray) and none of the user's RAY_* settings, and stopped by its session (never with `ray stop`, which stops every
Ray instance of the machine).
"""

import contextlib
import os
import re
import secrets
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

pytest.importorskip("ray", reason="the ray extra is part of the tests extra")  # never skipped under make test
# slow (a Ray head of its own), on the worker of the other Ray tests, not beside them
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]

TIMEOUT_S = 180
RAY = str(Path(sys.executable).with_name("ray"))
LOOPBACK = ("127.0.0.1", "::ffff:127.0.0.1", "::1")
# A driver: it prints the cluster's CPUs (1.0) where it connected.
DRIVER = "import ray; ray.init(address={!r}, log_to_driver=False); print(ray.cluster_resources()['CPU'])"
# ray_grid's local start with an actor and a task, held until its stdin closes.
LOCAL = """
import sys
from sb3_demaddpg.experiments.dispatch.ray_tasks import connect

connect("local", num_cpus=1)
import ray  # after connect, as in ray_grid

@ray.remote(num_cpus=0)
class Store:
    def ping(self):
        return 1

store = Store.remote()  # alive until the end
assert ray.get([store.ping.remote(), ray.remote(lambda: 1).remote()]) == [1, 1]
print("ready", flush=True)
sys.stdin.readline()
"""


def ray_env(folder, **settings):
    """
    This environment without the user's RAY_* settings, HOME and Ray's files in ``folder``, every Ray server on
    127.0.0.1 (a one-machine Ray keeps 127.0.0.1 as the node's address, where another takes this host's outward one).
    """
    env = {name: value for name, value in os.environ.items() if not name.startswith("RAY_")}
    env.update(HOME=str(folder / "home"), RAY_TMPDIR=str(folder), RAY_USAGE_STATS_ENABLED="0")
    env.update(RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0", **settings)
    # the head's proxy gives a Ray Client's server 30 s to come up by default, too little on a loaded 2-core machine
    env.setdefault("RAY_CLIENT_SERVER_CHECK_CHANNEL_TIMEOUT_S", "120")
    return env


@pytest.fixture()
def short_tmp():
    """A folder for HOME and Ray's files, its path short: Ray's socket paths in it must fit in 107 characters."""
    folder = Path(tempfile.mkdtemp(prefix="ray"))
    (folder / "home").mkdir()
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


def free_ports(n):
    sockets = [socket.socket() for _ in range(n)]
    for s in sockets:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in sockets]
    for s in sockets:
        s.close()
    return ports


def accepts(port):
    try:
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
    except OSError:
        return False
    return True


def session_pids(sid):
    """The live (not zombie) processes of session ``sid``: Ray's workers keep the session, in process groups of their own."""
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            state, _, _, session = stat.read_text().rpartition(")")[2].split()[:4]
        except (OSError, ValueError):
            continue  # gone meanwhile
        if int(session) == sid and state != "Z":
            pids.append(int(stat.parent.name))
    return pids


def _decode(address):
    """An address of /proc/net/tcp{,6} (hex, 32-bit words in host order: little-endian on x86) as text, and its port."""
    host, port = address.split(":")
    raw = bytes.fromhex(host)
    raw = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
    return socket.inet_ntop(socket.AF_INET if len(raw) == 4 else socket.AF_INET6, raw), int(port, 16)


def listening(pids):
    """(process name, address, port) of every TCP socket that one of ``pids`` listens on: /proc, no ss needed."""
    owner = {}
    for pid in pids:
        try:
            name = Path(f"/proc/{pid}/comm").read_text().strip()
            fds = list(Path(f"/proc/{pid}/fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                link = os.readlink(fd)
            except OSError:
                continue
            if link.startswith("socket:["):
                owner[link[len("socket:[") : -1]] = name
    found = []
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in owner:  # 0A: LISTEN; fields[9]: the socket's inode
                found.append((owner[fields[9]], *_decode(fields[1])))
    return found


def stop(process):
    """Stop ``process`` (the leader of a session of its own), then every process left in its session."""
    process.terminate()  # `ray start --block` stops its children itself on SIGTERM
    with contextlib.suppress(subprocess.TimeoutExpired):
        process.wait(timeout=15)
    deadline = time.monotonic() + 15
    while (left := session_pids(process.pid)) and time.monotonic() < deadline:
        for pid in left:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        time.sleep(0.2)
    process.wait(timeout=5)
    assert not session_pids(process.pid), f"processes of session {process.pid} left running"


def wait_for(ready, what, log):
    deadline = time.monotonic() + TIMEOUT_S
    while not ready():
        assert time.monotonic() < deadline, f"{what} not within {TIMEOUT_S} s:\n{log.read_text()[-3000:]}"
        time.sleep(0.2)


@pytest.fixture(scope="module")
def head(tmp_path_factory):
    """The README's head on 127.0.0.1 (its GCS and Ray Client ports free ones), its token in a file of its own."""
    token = tmp_path_factory.mktemp("head") / "auth_token"
    token.write_text(secrets.token_hex(32))
    log = token.with_name("head.log")
    folder = Path(tempfile.mkdtemp(prefix="ray"))  # short: Ray's socket paths in it must fit in 107 characters
    (folder / "home").mkdir()
    gcs, client = free_ports(2)
    command = [RAY, "start", "--head", "--block", "--node-ip-address", "127.0.0.1", "--port", str(gcs)]
    command += ["--ray-client-server-port", str(client), "--include-dashboard", "false", "--num-cpus", "1"]
    with log.open("w") as out:
        process = subprocess.Popen(
            command,
            env=ray_env(folder, RAY_AUTH_TOKEN_PATH=str(token)),
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    try:
        wait_for(lambda: "Ray runtime started" in log.read_text() and accepts(client), "the head started", log)
        sockets = listening(session_pids(process.pid))
        assert [s for s in sockets if s[1] not in LOOPBACK] == [], sockets  # this test's traffic stays on this machine
        yield SimpleNamespace(gcs=f"127.0.0.1:{gcs}", client=f"ray://127.0.0.1:{client}", token=token, folder=folder)
    finally:
        stop(process)
        shutil.rmtree(folder, ignore_errors=True)


def drive(head, address, **token):
    """
    A driver, in a process of its own, that connects to ``address`` with the token settings ``token``. Started again
    (up to 3 times) where the head's Ray Client proxy failed to start the driver's server, which a loaded machine
    sometimes makes it do before it has judged the token.
    """
    for _ in range(3):
        result = subprocess.run(
            [sys.executable, "-c", DRIVER.format(address)],
            env=ray_env(head.folder, **token),
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
        )
        if "Starting Ray client server failed" not in result.stderr:
            break
    return result


@pytest.mark.parametrize("via", ["gcs", "client"])
def test_a_driver_without_the_head_s_token_is_refused_naming_it(head, via):
    address = getattr(head, via)
    assert not (head.folder / "home" / ".ray").exists()  # nothing to fall back on
    for token in ({"RAY_AUTH_TOKEN": "not-" + head.token.read_text()}, {}):  # a wrong token, then none
        refused = drive(head, address, **token)
        assert refused.returncode != 0 and refused.stdout == ""
        error = refused.stderr.strip().splitlines()[-1]
        assert error.startswith("ray.exceptions.AuthenticationError: "), refused.stderr[-3000:]
        assert re.search("authentication token|token authentication", error, re.IGNORECASE) and "ray get-auth-token" in error
    # the head's token, through its file: the refusals above were the token's, not the address's
    connected = drive(head, address, RAY_AUTH_TOKEN_PATH=str(head.token))
    assert connected.returncode == 0, connected.stderr[-3000:]
    assert connected.stdout.split() == ["1.0"]


def test_a_local_start_listens_on_loopback_only(short_tmp):
    """``--ray local``: the GCS, the raylet, the driver, an actor and a task's worker all listen on 127.0.0.1."""
    env = ray_env(short_tmp)
    del env["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"]  # ray_grid's connect sets it
    log = short_tmp / "local.log"
    with log.open("w") as err:
        process = subprocess.Popen(
            [sys.executable, "-c", LOCAL],
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
            start_new_session=True,
        )
    try:
        ready, _, _ = select.select([process.stdout], [], [], TIMEOUT_S)
        assert ready and process.stdout.readline() == "ready\n", log.read_text()[-3000:]
        sockets = listening(session_pids(process.pid))
        assert {"gcs_server", "raylet", "ray::Store"} <= {name for name, _, _ in sockets}, sockets
        assert [s for s in sockets if s[1] not in LOOPBACK] == [], sockets
    finally:
        process.stdin.close()
        stop(process)
