"""Where sockets listen: a tcp hub binds the address it is given and its nodes the one that
reaches it (or --bind), never every interface unasked; an ipc hub folder must be private."""

import errno
import os
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from egoseek.messages import String
from egoseek.runtime import Node
from egoseek.runtime.security import SecurityError, check_private_directory
from egoseek.runtime.testing import HubProcess, free_tcp_port, key_folders

ROOT = os.geteuid() == 0


def _accepts(host: str, port: int) -> bool:
    """Whether something listens at host:port (a plain TCP connect)."""
    with socket.socket() as probe:
        probe.settimeout(2.0)
        code = probe.connect_ex((host, port))
    assert code in (0, errno.ECONNREFUSED), os.strerror(code)
    return code == 0


def _port(endpoint: str) -> int:
    return int(endpoint.rsplit(":", 1)[1])


def test_tcp_binds_the_address_named_and_never_every_interface(tmp_path):
    folders = key_folders(tmp_path, "robot")
    port = free_tcp_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {"EGOSEEK_HUB": address, "EGOSEEK_KEYS": str(folders["robot"])}
    with (
        HubProcess(address, keys=folders["robot"]),
        Node("named", environ=env, handle_signals=False) as named,
        Node(
            "everywhere", environ={**env, "EGOSEEK_BIND": "0.0.0.0"}, handle_signals=False
        ) as anywhere,
    ):
        named.service("s", String, String, lambda r: r)
        service = named.describe()["services"]["s"]["endpoint"]
        assert named.endpoint.startswith("tcp://127.0.0.1:") and service.startswith(
            "tcp://127.0.0.1:"
        )
        # 127.0.0.2 is this machine too: only a socket bound to every interface answers there
        for p in (port, port + 1, port + 2, _port(named.endpoint), _port(service)):
            assert _accepts("127.0.0.1", p)
            assert not _accepts("127.0.0.2", p), f"port {p} listens on every interface"
        # --bind 0.0.0.0 (asked for) listens everywhere and still advertises a reachable address
        assert anywhere.endpoint.startswith("tcp://127.0.0.1:")
        assert _accepts("127.0.0.2", _port(anywhere.endpoint))


def test_launch_refuses_addresses_of_another_machine_before_anything_starts(tmp_path):
    """A hub address, or a --bind, that is not this machine's: one line, exit 2, nothing run.
    192.0.2.1 is TEST-NET-1, never an address of a test machine."""
    folders = key_folders(tmp_path, "robot")
    launch = [sys.executable, "-m", "egoseek", "launch", "example", "--keys", str(folders["robot"])]
    local = f"tcp://127.0.0.1:{free_tcp_port()}"
    for extra, expected in (
        (["--hub", "tcp://192.0.2.1:7400"], ("not an address of this machine", "add --no-hub")),
        (["--hub", local, "--bind", "192.0.2.1"], ("cannot listen on 192.0.2.1 (--bind)",)),
    ):
        run = subprocess.run([*launch, *extra], capture_output=True, text=True, timeout=60)
        assert run.returncode == 2, run
        assert all(text in run.stderr for text in expected), run.stderr
        assert len(run.stderr.strip().splitlines()) == 1, run.stderr
        assert "started" not in run.stdout + run.stderr, run.stderr


def test_an_ipc_hub_folder_must_be_private(tmp_path):
    base = Path(tempfile.mkdtemp(prefix="eg-", dir="/tmp"))  # short: unix socket paths
    try:
        shared = base / "shared"
        shared.mkdir(mode=0o700)
        os.chmod(shared, 0o777)
        run = subprocess.run(
            [sys.executable, "-m", "egoseek.runtime.hub", "--address", str(shared)],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert run.returncode == 2 and f"Fix: chmod 700 {shared}" in run.stderr, run.stderr
        assert not (shared / "registry").exists()
        with pytest.raises(SecurityError, match="mode 0777"):
            Node("n", environ={"EGOSEEK_HUB": str(shared)}, handle_signals=False)
        # a private folder inside a folder anyone may change could be swapped: refused too
        open_parent = base / "open"
        (open_parent / "hub").mkdir(parents=True, mode=0o700)
        os.chmod(open_parent, 0o777)
        with pytest.raises(SecurityError, match=f"inside {open_parent} .*mode 0777"):
            check_private_directory(open_parent / "hub")
        os.chmod(open_parent, 0o1777)  # sticky, as /tmp: others cannot rename what is ours
        check_private_directory(open_parent / "hub")
        # a missing folder is made private, every level of it
        with Node("n", environ={"EGOSEEK_HUB": str(base / "new" / "run")}, handle_signals=False):
            for folder in (base / "new", base / "new" / "run"):
                assert folder.stat().st_mode & 0o777 == 0o700
    finally:
        subprocess.run(["rm", "-rf", str(base)], check=False)


@pytest.mark.skipif(not ROOT, reason="needs root to make a folder belong to another user")
def test_a_hub_folder_another_user_made_is_refused():
    """The issue's case: another user made the folder (mode 0777) before the graph started."""
    base = Path(tempfile.mkdtemp(prefix="eg-", dir="/tmp"))
    try:
        theirs = base / "theirs"
        theirs.mkdir()
        os.chown(theirs, 65534, 65534)
        os.chmod(theirs, 0o777)
        for check in (theirs,):
            with pytest.raises(SecurityError, match="belongs to uid 65534, not to you"):
                check_private_directory(check)
        run = subprocess.run(
            [sys.executable, "-m", "egoseek", "topic", "list", "--hub", str(theirs)],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert run.returncode == 2 and "belongs to uid 65534" in run.stderr, run.stderr
        # nor may a link on the way belong to someone else (they could point it anywhere)
        mine = base / "mine"
        mine.mkdir(mode=0o700)
        link = base / "link"
        link.symlink_to(mine)
        os.lchown(link, 65534, 65534)
        with pytest.raises(SecurityError, match="goes through the link"):
            check_private_directory(link)
    finally:
        subprocess.run(["rm", "-rf", str(base)], check=False)
