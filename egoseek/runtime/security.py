"""How one process's sockets join a graph: CURVE on tcp, a private folder for ipc.

Every socket of the runtime (the hub's, a node's publisher, services and subscriber, the CLI's
and the registry client's) is bound or connected through a :class:`Transport`:

- **tcp with keys** (``EGOSEEK_KEYS=DIR``, see :mod:`egoseek.runtime.keys`): every bound socket
  is a CURVE server with this machine's key pair, and a ZAP handler (pyzmq's
  ``zmq.auth.ThreadAuthenticator``, one per ZeroMQ context) admits only clients whose public
  key is in ``DIR/authorized/``; a refused peer is logged with its key's fingerprint and
  address, and nothing it sends reaches the node. Every connecting socket is a CURVE client
  that names the server's key: the hub's (``DIR/hub.key``, or this machine's own), or the one
  a node registered with its endpoint, which must itself be authorized.
- **tcp without keys** refuses to start, unless ``EGOSEEK_INSECURE=1`` (``--insecure``), which
  logs a warning at every start.
- **ipc** needs no keys: the folder of socket files must belong to this user with mode 0700,
  and no folder above it may let another user swap it (refused otherwise, naming the fix).

Bound tcp sockets listen on the address that reaches the hub (``EGOSEEK_BIND``, from
``--bind``, overrides it); they never listen on every interface unless that is asked for.
"""

from __future__ import annotations

import logging
import os
import socket
import stat
from collections.abc import Mapping
from pathlib import Path

import zmq

from . import keys as keyfiles
from .address import AddressError, HubAddress, parse_hub_address, route_host

KEYS_ENV = "EGOSEEK_KEYS"
INSECURE_ENV = "EGOSEEK_INSECURE"
BIND_ENV = "EGOSEEK_BIND"  # the interface a node binds its tcp sockets on (--bind)
HOST_ENV = "EGOSEEK_HOST"  # the address other machines reach this one at, when it differs
ANY_INTERFACE = ("0.0.0.0", "*")

log = logging.getLogger("egoseek.security")
_WARNED: set[str] = set()  # tcp addresses this process was warned about (--insecure)


class SecurityError(AddressError):
    """A graph this process may not join as configured (tcp without keys, bad keys, an unsafe
    ipc folder, a peer whose key is not authorized). The message says how to fix it."""


def _truthy(text: str | None) -> bool:
    return (text or "").strip().lower() in ("1", "true", "yes", "on")


class Transport:
    """Binds and connects one process's sockets for one graph; see the module docstring."""

    def __init__(
        self,
        address: HubAddress,
        keys: keyfiles.Keys | None = None,
        insecure: bool = False,
        bind_host: str | None = None,
        advertise_host: str | None = None,
        log: logging.Logger = log,
    ) -> None:
        self.address, self.keys, self.insecure = address, keys, insecure
        self.bind_host, self.advertise_host, self.log = bind_host, advertise_host, log

    @classmethod
    def from_environ(
        cls,
        address: str | HubAddress | None = None,
        environ: Mapping[str, str] | None = None,
        log: logging.Logger = log,
    ) -> Transport:
        """The transport EGOSEEK_KEYS / EGOSEEK_INSECURE / EGOSEEK_BIND / EGOSEEK_HOST ask for
        (from ``environ``, default os.environ); raises :class:`SecurityError` when the graph
        may not be joined that way."""
        env = os.environ if environ is None else environ
        address = parse_hub_address(address if address is not None else env.get("EGOSEEK_HUB"))
        if address.is_ipc:
            if address.directory.exists():
                check_private_directory(address.directory)
            return cls(address, log=log)
        folder = (env.get(KEYS_ENV) or "").strip()
        keys = keyfiles.load(folder) if folder else None
        insecure = keys is None and _truthy(env.get(INSECURE_ENV))
        if keys is None and not insecure:
            raise SecurityError(
                f"the graph at {address} is on tcp, and tcp needs CURVE keys so that no one "
                "else on the network can read the topics or drive the servos. Fix: "
                f"`egoseek keys generate DIR`, then {KEYS_ENV}=DIR or --keys DIR on every "
                "machine (docs/security.md); --insecure runs without them"
            )
        transport = cls(
            address,
            keys,
            insecure,
            (env.get(BIND_ENV) or "").strip() or None,
            (env.get(HOST_ENV) or "").strip() or None,
            log,
        )
        if insecure and str(address) not in _WARNED:
            _WARNED.add(str(address))  # once per process and address: a CLI verb makes several
            transport.log.warning(
                "INSECURE: %s without CURVE keys (--insecure): anyone who can reach its ports "
                "can read every topic, call every service and command the head",
                address,
            )
        return transport

    # -- what others need to know -------------------------------------------------------

    @property
    def curve(self) -> bool:
        return self.keys is not None

    @property
    def public_key(self) -> str:
        """This process's public key (z85 text) for the registry; "" without CURVE."""
        return self.keys.public.decode() if self.keys else ""

    def authorized_version(self) -> int:
        """Changes whenever keys are added to or removed from ``authorized/`` (0 without
        CURVE): a node tries again the publishers it declined when it does."""
        return self.keys.authorized_version() if self.keys else 0

    def describe(self) -> str:
        """One line: how this process joins the graph (for logs and --print)."""
        if self.address.is_ipc:
            return f"ipc in {self.address.directory} (a private folder, no keys)"
        if self.keys is None:
            return f"{self.address} WITHOUT keys (--insecure)"
        return (
            f"{self.address} with CURVE key {self.keys.name} ({self.keys.fingerprint}), "
            f"{len(self.keys.authorized)} authorized key(s) in {self.keys.directory}"
        )

    # -- servers ------------------------------------------------------------------------

    def serve(self, sock: zmq.Socket) -> None:
        """Make ``sock`` a CURVE server admitting only authorized keys (no-op without CURVE)."""
        if self.keys is None:
            return
        from .zap import gatekeeper  # pyzmq's auth thread (and asyncio): only for servers

        sock.zap_domain = gatekeeper(sock.context).admit(self.keys, self.log).encode()
        sock.curve_server = True
        sock.curve_secretkey = self.keys.secret
        sock.curve_publickey = self.keys.public

    def bind_hub(self, sock: zmq.Socket, endpoint: str) -> None:
        """Bind one of the hub's sockets at exactly the address named (tcp://*:P or
        tcp://0.0.0.0:P listen everywhere because the user wrote that)."""
        self.serve(sock)
        sock.bind(endpoint)

    def bind(self, sock: zmq.Socket, unique_name: str) -> str:
        """Bind a node's own socket (its publisher, a service) and return the endpoint to
        advertise: an ipc file beside the hub's, or a free port on the bind host."""
        self.serve(sock)
        if self.address.is_ipc:
            ensure_private_directory(self.address.directory)  # a node may start before its hub
            sock.bind(_ipc_endpoint(self.address, unique_name))
            return sock.getsockopt_string(zmq.LAST_ENDPOINT)
        host = self.bind_host or route_host(self.address.host)
        try:
            sock.bind(f"tcp://{host}:*")
        except zmq.ZMQError as exc:
            raise SecurityError(
                f"cannot bind a tcp socket on {host} ({exc}). Fix: --bind (EGOSEEK_BIND) an "
                "address of this machine that the other machines can reach"
            ) from None
        bound_host, port = sock.getsockopt_string(zmq.LAST_ENDPOINT)[6:].rsplit(":", 1)
        if self.advertise_host:
            bound_host = self.advertise_host
        elif bound_host in ANY_INTERFACE:
            bound_host = route_host(self.address.host)
        return f"tcp://{bound_host}:{port}"

    # -- clients ------------------------------------------------------------------------

    def connect_hub(self, sock: zmq.Socket, endpoint: str) -> None:
        """Connect to one of the hub's sockets, as a CURVE client of the hub's key."""
        if self.keys is not None:
            self._client(sock, self.keys.hub)
        sock.connect(endpoint)

    def connect(self, sock: zmq.Socket, endpoint: str, server_key: str | bytes = "") -> None:
        """Connect to a node's socket whose registered key is ``server_key``; raises
        :class:`SecurityError` (and connects nothing) when that key is not authorized here."""
        if self.keys is not None:
            key = server_key.encode() if isinstance(server_key, str) else bytes(server_key)
            if not key:
                raise SecurityError(f"{endpoint} has no CURVE key; this graph uses keys")
            try:
                self.keys = self.keys.refreshed()
            except keyfiles.KeysError as exc:
                self.log.warning("kept the authorized keys read before: %s", exc)
            if not self.keys.is_authorized(key):
                raise SecurityError(
                    f"not connecting to {endpoint}: its key {keyfiles.fingerprint(key)} is not "
                    f"in {self.keys.directory / keyfiles.AUTHORIZED} (authorize it there if "
                    "that machine belongs to the graph)"
                )
            self._client(sock, key)
        sock.connect(endpoint)

    def _client(self, sock: zmq.Socket, server_key: bytes) -> None:
        # libzmq copies these options into each connection when connect() is called, so one
        # SUB socket can talk to many servers, each with its own key
        sock.curve_secretkey = self.keys.secret
        sock.curve_publickey = self.keys.public
        sock.curve_serverkey = server_key

    def explain_refusal(self, events: set[int]) -> str | None:
        """Why the hub did not answer, from a client socket's monitor ``events``, or None."""
        who = f"the hub at {self.address}"
        fix_keys = f"Fix: {KEYS_ENV}=DIR or --keys DIR (docs/security.md)"
        if zmq.EVENT_HANDSHAKE_FAILED_AUTH in events:
            if self.keys is None:
                return f"{who} refused this connection"
            return (
                f"{who} refused this machine's key {self.keys.name} ({self.keys.fingerprint}). "
                f"Fix: on the hub's machine, `egoseek keys authorize DIR {self.keys.name}.key` "
                "with this machine's public key"
            )
        if self.keys is None:
            if events:
                return f"{who} broke off the handshake: it requires CURVE keys. {fix_keys}"
            return None
        if zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL in events:
            return f"{who} does not speak CURVE (was it started with --insecure?)"
        if zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL in events:
            hub_file = self.keys.directory / keyfiles.HUB_KEY
            source = hub_file if hub_file.exists() else "this machine's own: no hub.key"
            return (
                f"the CURVE handshake with {who} failed: the hub's key is not "
                f"{keyfiles.fingerprint(self.keys.hub)} ({source}), or it runs without keys. "
                "Fix: `egoseek keys authorize DIR HUB.key --hub` with the hub machine's public key"
            )
        return None


def check_local_address(address: HubAddress) -> None:
    """Refuse to start a hub at a tcp address that is not this machine's (the hub runs on
    another machine: join it instead)."""
    problem = _not_local(address.host)
    if problem:
        raise SecurityError(
            f"cannot start a hub at {address}: {address.host} is not an address of this machine "
            f"({problem}). Fix: to join the hub running there, add --no-hub; to run the "
            "hub here, name an address of this machine"
        )


def check_bind_host(host: str) -> None:
    """Refuse a --bind (EGOSEEK_BIND) that is not an address of this machine, before any node
    starts and fails on it."""
    problem = _not_local(host)
    if problem:
        raise SecurityError(
            f"cannot listen on {host} (--bind): it is not an address of this machine "
            f"({problem}). Fix: --bind an address of this machine that the other machines "
            "can reach (`ip -brief address` lists them), or leave --bind out"
        )


def _not_local(host: str) -> str | None:
    """Why ``host`` cannot be bound here (a probe bind on a free port), or None."""
    if host in ANY_INTERFACE:
        return None
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
            probe.bind((host, 0))
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


# -- private ipc folders --------------------------------------------------------------------


def ensure_private_directory(directory: Path) -> None:
    """Create ``directory`` and any missing folder above it (mode 0700) if it is missing, then
    :func:`check_private_directory`."""
    missing = [p for p in [directory, *directory.parents] if not p.exists()]
    for folder in reversed(missing):
        try:
            folder.mkdir(mode=0o700)
        except FileExistsError:
            pass  # another process of the graph made it just now
        except OSError as exc:
            raise SecurityError(f"cannot create the hub folder {directory}: {exc}") from None
    check_private_directory(directory)


def check_private_directory(directory: Path) -> None:
    """Refuse an ipc folder another user could use or swap: it must be this user's with no
    access for others; every folder above it must be this user's or root's and not writable
    by others (unless sticky, as /tmp is); a symbolic link on the way must be this user's or
    root's."""
    me = os.getuid()
    fix = f"use a folder of your own (EGOSEEK_HUB=/tmp/egoseek-{me}/run, or --isolated)"
    named = Path(directory).absolute()
    for link in (p for p in [named, *named.parents] if p.is_symlink()):
        owner = link.lstat().st_uid
        if owner not in (me, 0):
            raise SecurityError(
                f"hub folder {directory} goes through the link {link} of uid {owner}, who "
                f"could point it elsewhere. Fix: {fix}"
            )
    real = Path(os.path.realpath(named))
    info = real.stat()
    if not stat.S_ISDIR(info.st_mode):
        raise SecurityError(f"hub folder {directory} is not a folder. Fix: {fix}")
    if info.st_uid != me:
        raise SecurityError(
            f"hub folder {directory} belongs to uid {info.st_uid}, not to you (uid {me}): its "
            f"owner could replace the sockets and read what your nodes send. Fix: {fix}"
        )
    if info.st_mode & 0o077:
        raise SecurityError(
            f"hub folder {directory} has mode {stat.S_IMODE(info.st_mode):04o}: other users could "
            f"reach or replace its sockets. Fix: chmod 700 {directory}"
        )
    for parent in real.parents:
        info = parent.stat()
        writable = info.st_mode & 0o022 and not info.st_mode & stat.S_ISVTX
        if info.st_uid not in (me, 0) or writable:
            raise SecurityError(
                f"hub folder {directory} is inside {parent} (uid {info.st_uid}, mode "
                f"{stat.S_IMODE(info.st_mode):04o}), where another user could swap it. Fix: "
                f"put the hub folder under folders only you (or root) can change, e.g. "
                f"/tmp/egoseek-{me}/run"
            )


def _ipc_endpoint(address: HubAddress, name: str) -> str:
    from .address import ipc_endpoint

    return ipc_endpoint(address.directory / name)
