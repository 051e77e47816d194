"""Where a graph lives: the hub's address and the ZeroMQ endpoints derived from it.

``EGOSEEK_HUB`` names the hub:

- a directory (``/tmp/egoseek-run``): every socket is an ipc:// file in it (one machine);
- ``tcp://host:port``: the hub listens on ``host`` (that address only: ``0.0.0.0`` for every
  interface) at ``port`` (registry), ``port+1`` (publishers connect) and ``port+2``
  (subscribers connect); nodes on other machines reach it over the network (with CURVE keys:
  egoseek/runtime/security.py);
- unset: the per-user default directory ``/tmp/egoseek-$UID/default``.
"""

from __future__ import annotations

import dataclasses
import os
import socket
from pathlib import Path

HUB_ENV = "EGOSEEK_HUB"
# Linux limits a unix socket path to 107 bytes; keep our names well under it.
MAX_IPC_PATH = 100


class AddressError(ValueError):
    """An EGOSEEK_HUB value that cannot name a hub."""


def default_hub_dir() -> Path:
    """The per-user default hub directory, used when EGOSEEK_HUB is unset."""
    return Path(f"/tmp/egoseek-{os.getuid()}") / "default"


@dataclasses.dataclass(frozen=True)
class HubAddress:
    """A parsed hub address; ``directory`` for ipc, ``host``/``port`` for tcp."""

    directory: Path | None = None
    host: str = ""
    port: int = 0

    @property
    def is_ipc(self) -> bool:
        return self.directory is not None

    def __str__(self) -> str:
        return str(self.directory) if self.is_ipc else f"tcp://{self.host}:{self.port}"

    def _endpoint(self, name: str, offset: int) -> str:
        if self.is_ipc:
            return ipc_endpoint(self.directory / name)
        return f"tcp://{self.host}:{self.port + offset}"

    @property
    def registry(self) -> str:
        """ROUTER socket of the hub's registry (nodes register and heartbeat here)."""
        return self._endpoint("registry", 0)

    @property
    def publish(self) -> str:
        """The hub's XSUB socket: publishers connect here."""
        return self._endpoint("pub", 1)

    @property
    def subscribe(self) -> str:
        """The hub's XPUB socket: subscribers connect here."""
        return self._endpoint("sub", 2)


def ipc_endpoint(path: Path) -> str:
    text = str(path)
    if len(text) > MAX_IPC_PATH:
        raise AddressError(
            f"ipc socket path {text!r} is {len(text)} bytes, over the {MAX_IPC_PATH}-byte limit "
            f"of unix sockets; set {HUB_ENV} to a shorter directory (e.g. /tmp/egoseek-run)"
        )
    return f"ipc://{text}"


def parse_hub_address(value: str | os.PathLike | HubAddress | None = None) -> HubAddress:
    """Parse an address (``None`` reads EGOSEEK_HUB, then falls back to the default)."""
    if isinstance(value, HubAddress):
        return value
    if value is None:
        value = os.environ.get(HUB_ENV) or default_hub_dir()
    text = str(value).strip()
    if text.startswith("tcp://"):
        host, sep, port = text[len("tcp://") :].rpartition(":")
        if not sep or not host or not port.isdigit():
            raise AddressError(f"bad hub address {text!r}: expected tcp://HOST:PORT")
        if not 1 <= int(port) <= 65533:
            raise AddressError(
                f"bad hub address {text!r}: the hub uses PORT, PORT+1 and PORT+2, so PORT must "
                "be 1-65533 (e.g. 7400)"
            )
        return HubAddress(host=host, port=int(port))
    if "://" in text:
        raise AddressError(f"bad hub address {text!r}: use a directory (ipc) or tcp://HOST:PORT")
    return HubAddress(directory=Path(text).expanduser().absolute())


def route_host(hub_host: str) -> str:
    """The address of this machine's interface that routes to ``hub_host``: where a node
    binds its tcp sockets, and what it tells the hub (the loopback address for a local hub)."""
    if hub_host in ("localhost", "127.0.0.1", "::1", "*", "0.0.0.0"):
        return "127.0.0.1"
    try:  # the local interface that routes to the hub; UDP connect sends nothing
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.connect((hub_host, 9))
            return probe.getsockname()[0]
    except OSError as exc:
        raise AddressError(
            f"no route from this machine to the hub's host {hub_host!r} ({exc}). Fix: check "
            "the hub address and the network, or name the interface to bind with --bind "
            "(EGOSEEK_BIND)"
        ) from None
