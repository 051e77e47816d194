"""Someone on the network without a key: bare pyzmq against a graph's sockets.

``python stranger.py ENDPOINTS_JSON SECONDS`` where ENDPOINTS_JSON is
``{"hub": "tcp://H:P", "publishers": [...], "services": [...]}``. For SECONDS it publishes
``head/command`` (pan 1.5, tilt 0.5, stamp 4242.0) into the hub's proxy (the way in for
publishers outside the Node API), subscribes to everything on the proxy and on every
publisher, asks the registry to register the name ``camera`` and for the graph, and calls every
service, on new connections every half second. Prints one JSON line: how many messages it
read and how many answers it got.
"""

import json
import sys
import time

import msgpack
import zmq

from egoseek.messages import HeadCommand, to_frames
from egoseek.runtime.address import parse_hub_address

STAMP = 4242.0  # the stranger's head/command, recognisable in a log


def main() -> None:
    endpoints, seconds = json.loads(sys.argv[1]), float(sys.argv[2])
    hub = parse_hub_address(endpoints["hub"])
    context = zmq.Context.instance()

    def sock(kind: int, endpoint: str) -> zmq.Socket:
        s = context.socket(kind)
        s.linger = 0
        s.connect(endpoint)
        return s

    command = to_frames(HeadCommand(stamp=STAMP, pan=1.5, tilt=0.5), 0, "stranger")
    register = {"op": "register", "id": 1, "node": {"name": "camera", "pid": 1, "endpoint": ""}}
    read = answers = attempts = 0
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        # libzmq gives up on a connection refused in the handshake, so knock again, on new
        # connections, every half second
        writer = sock(zmq.PUB, hub.publish)
        readers = [sock(zmq.SUB, e) for e in [hub.subscribe, *endpoints["publishers"]]]
        for reader in readers:
            reader.subscribe(b"")
        registry = sock(zmq.DEALER, hub.registry)
        callers = [sock(zmq.DEALER, e) for e in endpoints["services"]]
        registry.send(msgpack.packb(register))
        registry.send(msgpack.packb({"op": "graph", "id": 2}))
        for caller in callers:
            caller.send_multipart([b"", b"\x01" * 8, *command])
        attempts += 1
        round_end = min(deadline, time.monotonic() + 0.5)
        while time.monotonic() < round_end:
            writer.send_multipart([b"head/command", *command])
            time.sleep(0.02)
            read += sum(_drain(reader) for reader in readers)
            answers += sum(_drain(asker) for asker in [registry, *callers])
        for s in [writer, *readers, registry, *callers]:
            s.close()
    sockets = 1 + len(readers) + 1 + len(callers)
    print(json.dumps({"read": read, "answers": answers, "sockets": sockets, "rounds": attempts}))


def _drain(sock: zmq.Socket) -> int:
    count = 0
    while sock.poll(0):
        sock.recv_multipart()
        count += 1
    return count


if __name__ == "__main__":
    main()
