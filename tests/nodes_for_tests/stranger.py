"""Someone on the network without a key: bare pyzmq against a graph's sockets.

``python stranger.py ENDPOINTS_JSON SECONDS`` where ENDPOINTS_JSON is
``{"hub": "tcp://H:P", "publishers": [...], "services": [...]}``. For SECONDS it publishes
``head/command`` (pan 1.5, tilt 0.5, stamp 4242.0) into the hub's proxy (the way in for
publishers outside the Node API), subscribes to everything on the proxy and on every
publisher, asks the registry to register the name ``camera`` and for the graph, and calls every
service. Prints one JSON line: how many messages it read and how many answers it got.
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
    writers = [sock(zmq.PUB, hub.publish)]
    readers = [sock(zmq.SUB, e) for e in [hub.subscribe, *endpoints["publishers"]]]
    for reader in readers:
        reader.subscribe(b"")
    askers = [sock(zmq.DEALER, hub.registry)] + [sock(zmq.DEALER, e) for e in endpoints["services"]]
    register = {"op": "register", "id": 1, "node": {"name": "camera", "pid": 1, "endpoint": ""}}
    askers[0].send(msgpack.packb(register))
    askers[0].send(msgpack.packb({"op": "graph", "id": 2}))
    for asker in askers[1:]:
        asker.send_multipart([b"", b"\x01" * 8, *command])
    read = answers = 0
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        for writer in writers:
            writer.send_multipart([b"head/command", *command])
        time.sleep(0.02)
        for reader in readers:
            while reader.poll(0):
                reader.recv_multipart()
                read += 1
        for asker in askers:
            while asker.poll(0):
                asker.recv_multipart()
                answers += 1
    print(json.dumps({"read": read, "answers": answers, "sockets": len(readers) + len(askers)}))


if __name__ == "__main__":
    main()
