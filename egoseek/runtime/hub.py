"""The hub: a registry of nodes, topics and services, and an XSUB/XPUB proxy.

Run it with ``python -m egoseek.runtime.hub [--address DIR|tcp://HOST:PORT]`` (the launcher
does). The registry (a ROUTER socket) records what each node publishes, subscribes to and
serves, and where its publisher socket is; it tells every subscriber which publishers to
connect to (in replies, and pushed the moment a publisher comes or goes), so topic messages go
straight from publisher to subscriber in one hop. A node whose heartbeats stop for
``--heartbeat-timeout`` seconds is dropped. The proxy (libzmq's C loop, in its own thread)
carries messages from publishers outside the Node API; every node's SUB socket connects to it.

The hub holds no state a node cannot give it again: killed, topics keep flowing; restarted at
the same address, it relearns the graph as the nodes' heartbeats come back unknown and they
register again (ZeroMQ reconnects by itself).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

import msgpack
import zmq

from .address import AddressError, HubAddress, parse_hub_address
from .registry import hub_ping
from .registry_checks import BadRequest, check_request
from .security import INSECURE_ENV, KEYS_ENV, Transport, ensure_private_directory
from .topics import RateLimitedLog
from .zap import HandshakeWatch, stop_gatekeeper

log = logging.getLogger("egoseek.hub")
PID_FILE = "hub.pid"
MAX_REQUEST_BYTES = 4 * 2**20  # a registry request is a node's description: small


@dataclasses.dataclass
class NodeRecord:
    info: dict[str, Any]
    last_seen: float
    identity: bytes | None = None  # the node's registry socket, for pushes
    peers_sent: list[str] | None = None  # the publisher endpoints it was last told
    token: str = ""  # the owner's secret: only it may heartbeat, re-register or leave
    stats: dict[str, Any] = dataclasses.field(default_factory=dict)  # its last counters


class Hub:
    """Topic proxy plus registry, bound at ``address``; :meth:`run` serves until :meth:`stop`.
    ``transport`` (default: from the environment) makes its tcp sockets CURVE servers."""

    def __init__(
        self,
        address: HubAddress,
        heartbeat_timeout: float = 3.0,
        hwm: int = 1000,
        transport: Transport | None = None,
    ) -> None:
        self.address = address
        self.transport = transport or Transport.from_environ(address, log=log)
        self.hwm = hwm
        self.heartbeat_timeout = heartbeat_timeout
        self.nodes: dict[str, NodeRecord] = {}
        self.graph_changed = False  # set by bookkeeping; the loop then pushes new peer lists
        self.bad_requests = 0  # refused as malformed: counted, logged at most every 5 s a kind
        self.problems = RateLimitedLog(log)
        self.host = socket.gethostname()
        self._stopping = threading.Event()
        self._context = zmq.Context()
        if address.is_ipc:
            ensure_private_directory(address.directory)
            remove_stale_sockets(address.directory)
        self._registry = self._bind(zmq.ROUTER, address.registry)
        self._xsub = self._bind(zmq.XSUB, address.publish)
        self._xpub = self._bind(zmq.XPUB, address.subscribe)
        self._control = self._context.socket(zmq.PAIR)
        self._control.bind("inproc://hub-control")
        self._watch = (  # peers refused before they could show a key
            HandshakeWatch({"registry": self._registry, "pub": self._xsub, "sub": self._xpub}, log)
            if self.transport.curve
            else None
        )
        self._proxy = threading.Thread(target=self._run_proxy, name="hub-proxy", daemon=True)

    def _bind(self, kind: int, endpoint: str) -> zmq.Socket:
        sock = self._context.socket(kind)
        sock.linger = 0
        sock.sndhwm = sock.rcvhwm = self.hwm
        try:
            self.transport.bind_hub(sock, endpoint)
        except zmq.ZMQError as exc:
            sock.close()
            raise AddressError(f"hub cannot bind {endpoint}: {exc}") from None
        return sock

    def _run_proxy(self) -> None:
        control = self._context.socket(zmq.PAIR)
        control.connect("inproc://hub-control")
        try:
            zmq.proxy_steerable(self._xsub, self._xpub, None, control)
        except zmq.ZMQError:
            pass  # context terminated while stopping
        finally:
            control.close(linger=0)

    # -- the registry ---------------------------------------------------------------------

    def handle(self, request: Any, identity: bytes | None = None) -> dict[str, Any]:
        """Answer one registry request (bookkeeping only: the caller does the sockets). A
        request that does not have the registry's shape is refused, counted and logged."""
        try:
            op = check_request(request)
        except BadRequest as exc:
            self.bad_requests += 1
            self.problems.warning("request", f"refused a bad registry request: {exc}")
            return {"error": f"bad registry request: {exc}"}
        now = time.monotonic()
        if op == "heartbeat":
            record = self.nodes.get(request["name"])
            if record is None or not self._owner(record, request):
                return {"known": False}
            record.last_seen = now
            record.identity = identity
            if "stats" in request:
                record.stats = request["stats"]
            record.peers_sent = self.peers(record.info)
            return {"known": True, "peers": record.peers_sent}
        if op == "register":
            return self._register(request, identity, now)
        if op == "unregister":
            record = self.nodes.get(request["name"])
            if record is not None and self._owner(record, request):
                del self.nodes[request["name"]]
                self.graph_changed = True
                log.info("node %r left", request["name"])
            return {}
        if op == "lookup":
            return {"service": self.services().get(request["service"])}
        if op == "graph":
            return self.graph(now)
        return {"pid": os.getpid(), "address": str(self.address)}

    @staticmethod
    def _owner(record: NodeRecord, request: dict[str, Any]) -> bool:
        return record.token == request["token"] and record.info.get("pid") == request["pid"]

    def _register(self, request: dict, identity: bytes | None, now: float) -> dict[str, Any]:
        """A name belongs to the process that registered it for as long as it lives: another
        process asking for it is refused, unless the owner is gone (its heartbeats stopped, or
        its pid on this machine no longer exists: a respawned node takes its name at once).
        A node refused its name keeps asking, and gets it once the name is free again."""
        info, token = request["node"], request["token"]
        name, pid = info["name"], info["pid"]
        old = self.nodes.get(name)
        if old is not None and old.token != token:
            if self._alive(old, now):
                self.problems.warning(
                    ("name", name, pid),
                    f"refused node {name!r} (pid {pid} on {info.get('host') or '?'}): the name "
                    f"belongs to pid {old.info.get('pid')} on {old.info.get('host') or '?'}",
                )
                return {
                    "error": f"the name {name!r} belongs to a running node (pid "
                    f"{old.info.get('pid')} on {old.info.get('host') or '?'}); names must be "
                    "unique: rename one (EGOSEEK_NODE_NAME, or the launch file)"
                }
            log.info("node %r (pid %s) takes the name from pid %s, which is gone",
                     name, pid, old.info.get("pid"))  # fmt: skip
        elif old is None:
            log.info("node %r registered (pid %s)", name, pid)
        record = NodeRecord(info, now, identity, self.peers(info), token)
        if old is not None and old.token == token:
            record.stats = old.stats
        self.nodes[name] = record
        self.graph_changed = True
        return {"known": True, "peers": record.peers_sent}

    def _alive(self, record: NodeRecord, now: float) -> bool:
        """Whether the owner of a name still runs: it heartbeats, and when it said it runs on
        this machine, its pid exists."""
        if now - record.last_seen > self.heartbeat_timeout:
            return False
        if record.info.get("host") == self.host:
            return _alive(record.info["pid"])
        return True

    def peers(self, info: dict[str, Any]) -> list[list[str]]:
        """``[endpoint, CURVE key]`` of the nodes that publish what ``info``'s node subscribes
        to (the key is "" without CURVE)."""
        wanted = set(info.get("subscribes", {}))
        everything = bool(info.get("subscribes_all"))
        out = []
        for record in self.nodes.values():
            publishes = record.info.get("publishes", {})
            endpoint = record.info.get("endpoint")
            if endpoint and publishes and (everything or wanted.intersection(publishes)):
                out.append([endpoint, record.info.get("key", "")])
        return sorted(out)

    def services(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for name, record in self.nodes.items():
            for service, spec in record.info.get("services", {}).items():
                out[service] = {"node": name, **spec}
        return out

    def graph(self, now: float) -> dict[str, Any]:
        nodes = [self._node_entry(name, r, now) for name, r in sorted(self.nodes.items())]
        hub = {"address": str(self.address), "pid": os.getpid(), "bad_requests": self.bad_requests}
        return {
            "hub": hub,
            "nodes": nodes,
            "topics": self._topics(),
            "services": dict(sorted(self.services().items())),
        }

    @staticmethod
    def _node_entry(name: str, record: NodeRecord, now: float) -> dict[str, Any]:
        info = record.info
        return {
            "name": name,
            "pid": info.get("pid"),
            "host": info.get("host", ""),
            "endpoint": info.get("endpoint", ""),
            "key": info.get("key", ""),
            "publishes": {t: v[0] for t, v in info.get("publishes", {}).items()},
            "subscribes": {t: v[0] for t, v in info.get("subscribes", {}).items()},
            "subscribes_all": bool(info.get("subscribes_all")),
            "services": {
                service: {**spec, **record.stats.get("services", {}).get(service, {})}
                for service, spec in info.get("services", {}).items()
            },  # with each one's calls, bad_requests and failed
            "age_s": round(now - record.last_seen, 3),
            "subscriptions": record.stats.get("subscriptions", []),  # queues and drops
            "dropped": record.stats.get("dropped", {}),  # malformed messages
        }

    def _topics(self) -> dict[str, dict[str, Any]]:
        """Per topic: its type(s) and who publishes and subscribes (raw subscribers: type *)."""
        topics: dict[str, dict[str, Any]] = {}
        for name, record in sorted(self.nodes.items()):
            for role, key in (("publishers", "publishes"), ("subscribers", "subscribes")):
                for topic, (type_name, schema_hash) in record.info.get(key, {}).items():
                    entry = topics.setdefault(
                        topic, {"types": {}, "publishers": [], "subscribers": []}
                    )
                    entry[role].append(name)
                    if type_name != "*":
                        entry["types"].setdefault(type_name, schema_hash)
        everything = [n for n, r in sorted(self.nodes.items()) if r.info.get("subscribes_all")]
        for topic, entry in topics.items():
            entry["subscribers"] += [n for n in everything if n not in entry["subscribers"]]
            entry["queues"] = {  # each subscriber's queue counters ("*": one of every topic)
                name: [q for q in self.nodes[name].stats.get("subscriptions", ())
                       if q.get("topic") in (topic, "*")]
                for name in entry["subscribers"]
            }  # fmt: skip
            types = entry.pop("types")
            entry["types"] = list(types)
            entry["type"] = next(iter(types), "")
            entry["schema_hash"] = next(iter(types.values()), "")
        return dict(sorted(topics.items()))

    def drop_silent_nodes(self) -> None:
        now = time.monotonic()
        for name, record in list(self.nodes.items()):
            if now - record.last_seen > self.heartbeat_timeout:
                del self.nodes[name]
                self.graph_changed = True
                log.warning(
                    "dropped node %r (pid %s): no heartbeat for %.1f s",
                    name,
                    record.info.get("pid"),
                    self.heartbeat_timeout,
                )

    # -- the loop -----------------------------------------------------------------------

    def run(self) -> None:
        self._proxy.start()
        if self.address.is_ipc:
            (self.address.directory / PID_FILE).write_text(str(os.getpid()))
        log.info(
            "hub listening at %s (pid %d): %s", self.address, os.getpid(), self.transport.describe()
        )
        try:
            while not self._stopping.is_set():
                if self._registry.poll(100, zmq.POLLIN):
                    self._serve_one()
                self.drop_silent_nodes()
                if self.graph_changed:
                    self._push_peers()
        finally:
            self._close()

    def _serve_one(self) -> None:
        frames = self._registry.recv_multipart()
        identity = frames[0]
        if len(frames) != 2 or len(frames[1]) > MAX_REQUEST_BYTES:
            self.bad_requests += 1
            self.problems.warning(
                "frames", f"refused a bad registry request: {len(frames) - 1} frame(s), "
                f"{sum(map(len, frames[1:]))} bytes (a request is one msgpack map)",
            )  # fmt: skip
            return
        try:
            request = msgpack.unpackb(frames[1])
        except Exception as exc:  # msgpack raises many kinds
            request = exc
        if isinstance(request, Exception):
            self.bad_requests += 1
            self.problems.warning("msgpack", f"refused a bad registry request: {request}")
            reply = {"error": f"bad registry request: not msgpack ({request})"}
        else:
            try:
                reply = self.handle(request, identity)
            except Exception:  # a bug of ours: log it, answer, keep serving
                log.exception("registry request failed")
                reply = {"error": "the hub failed to answer this request (see its log)"}
        request_id = request.get("id") if isinstance(request, dict) else None
        reply["id"] = request_id if type(request_id) is int else None
        self._registry.send_multipart([identity, msgpack.packb(reply)])

    def _push_peers(self) -> None:
        """Tell every node whose publishers changed where they are now."""
        self.graph_changed = False
        for record in self.nodes.values():
            peers = self.peers(record.info)
            if record.identity is not None and peers != record.peers_sent:
                record.peers_sent = peers
                self._registry.send_multipart(
                    [record.identity, msgpack.packb({"op": "push", "peers": peers})]
                )

    def stop(self) -> None:
        self._stopping.set()

    def _close(self) -> None:
        self._control.send(b"TERMINATE")
        self._proxy.join(timeout=2.0)
        if self._watch is not None:
            self._watch.close()
        for sock in (self._registry, self._xsub, self._xpub, self._control):
            sock.close(linger=0)
        stop_gatekeeper(self._context)
        self._context.term()
        if self.address.is_ipc:
            for name in ("registry", "pub", "sub", PID_FILE):
                try:
                    (self.address.directory / name).unlink()
                except FileNotFoundError:
                    pass
        log.info("hub at %s stopped", self.address)


def running_hub_pid(address: HubAddress, transport: Transport | None = None) -> int | None:
    """The pid of a live hub at ``address``. For ipc, the directory's hub.pid file says (a
    registry slow to answer on a loaded machine must not let a second hub take the address);
    for tcp, the registry must answer."""
    if address.is_ipc:
        try:
            pid = int((address.directory / PID_FILE).read_text())
        except (FileNotFoundError, ValueError):
            pid = None
        if pid is not None and _alive(pid) and b"egoseek.runtime.hub" in _cmdline(pid):
            return pid
        if pid is not None:
            return None  # a stale file: that hub was killed
    running = hub_ping(address, timeout=2.0, transport=transport)
    return None if running is None else running.get("pid")


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b"egoseek.runtime.hub"  # no /proc (not Linux): trust the pid


def remove_stale_sockets(directory: Path) -> None:
    """Delete the socket files of node processes that no longer exist (killed ones leave them)."""
    for path in list(directory.glob("pub-*")) + list(directory.glob("srv-*")):
        pid = path.name.split("-")[1]
        if pid.isdigit() and not _alive(int(pid)):
            path.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m egoseek.runtime.hub",
        description="Run the egoseek hub (topic proxy and registry).",
        epilog=(
            "examples:\n"
            "  python -m egoseek.runtime.hub                        # EGOSEEK_HUB or the default\n"
            "  python -m egoseek.runtime.hub --address /tmp/eg-run  # ipc sockets in that dir\n"
            "  python -m egoseek.runtime.hub --address tcp://10.0.0.2:7400 --keys ~/.egoseek/keys\n"
            "\n"
            "A tcp hub binds the address named (tcp://0.0.0.0:PORT for every interface) and\n"
            "needs CURVE keys (--keys or EGOSEEK_KEYS; `egoseek keys generate DIR`), or\n"
            "--insecure to run without them. See docs/security.md.\n"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--address", help="a directory (ipc) or tcp://HOST:PORT")
    parser.add_argument(
        "--keys", metavar="DIR", help=f"CURVE key folder for tcp (default: ${KEYS_ENV})"
    )
    parser.add_argument(
        "--insecure", action="store_true", help="tcp without keys: anyone can join (warns)"
    )
    parser.add_argument(
        "--heartbeat-timeout",
        type=float,
        default=3.0,
        help="drop a node after this many seconds without a heartbeat (default 3)",
    )
    parser.add_argument(
        "--hwm",
        type=int,
        default=1000,
        help="messages queued per subscriber before new ones are dropped (default 1000)",
    )
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO, format="%(levelname)s %(message)s"
    )  # the launcher prefixes [hub]
    if args.keys:
        os.environ[KEYS_ENV] = args.keys
    if args.insecure:
        os.environ[INSECURE_ENV] = "1"
    try:
        address = parse_hub_address(args.address)
        transport = Transport.from_environ(address, log=log)
        running = running_hub_pid(address, transport)
        if running is not None:
            print(f"error: a hub is already running at {address} (pid {running})", file=sys.stderr)
            return 2
        hub = Hub(address, args.heartbeat_timeout, args.hwm, transport)
    except AddressError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: hub.stop())
    hub.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
