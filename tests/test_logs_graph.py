"""Record and play against a real graph: hub and node processes, the egoseek CLI, real files."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from egoseek.logs import LogError, LogReader, LogWriter
from egoseek.messages import Clock, DepthImage, HeadState

PUBLISHER = '''
"""Test publisher: head/state (pan = n) at `rate`, camera/depth (84x84 float32) every 10th."""
import numpy as np
from egoseek.messages import DepthImage, HeadState
from egoseek.runtime import Node

node = Node("pub")
head = node.publisher("head/state", HeadState)
camera = node.publisher("camera/depth", DepthImage)
count = iter(range(10**9))

def tick():
    n = next(count)
    head.publish(HeadState(stamp=node.now(), pan=float(n), tilt=0.0))
    if n % 10 == 0:
        frame = np.full((84, 84), n, np.float32)
        camera.publish(DepthImage(stamp=node.now(), depth=frame, mask=np.zeros((84, 84), np.uint8)))

node.timer(node.param("rate", 100.0), tick)
node.log.info("pub ready")
node.spin()
'''

T0 = 1_800_000_000 * 10**9
# Subscribers learn of a new publisher from the hub's heartbeat replies, which a loaded machine
# slows down; the player's --delay (1 s by default) waits for them. Tests give it more room.
DELAY = ("--delay", "1.5")


@pytest.fixture
def publisher(spawn_node, tmp_path):
    script = tmp_path / "publisher.py"
    script.write_text(PUBLISHER)

    def start(rate: float = 100.0):
        process = spawn_node(str(script), name="pub", params={"rate": rate})
        process.wait_for_output("pub ready", timeout=20)
        return process

    return start


class Cli:
    """``python -m egoseek ARGS`` in the hub's environment; stderr goes to a file. A process
    still running when its test ends (a failed assertion before ``finish``) is killed by
    ``kill_leftovers``."""

    running: list[subprocess.Popen] = []

    def __init__(self, hub, tmp_path: Path, *args: str, env: dict | None = None) -> None:
        self.err_path = tmp_path / f"cli-{args[0]}-{time.monotonic_ns()}.err"
        with open(self.err_path, "wb") as err:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "egoseek.logs.cli", *args],
                env={**hub.env, **(env or {})},
                stdout=subprocess.PIPE,
                stderr=err,
                text=True,
            )
        Cli.running.append(self.proc)

    @classmethod
    def kill_leftovers(cls) -> None:
        for proc in cls.running:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
        cls.running.clear()

    def stderr(self) -> str:
        return self.err_path.read_text()

    def wait_for_stderr(self, text: str, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        while text not in self.stderr():
            assert self.proc.poll() is None, self.stderr()
            assert time.monotonic() < deadline, f"never printed {text!r}: {self.stderr()}"
            time.sleep(0.05)

    def finish(self, timeout: float = 30.0) -> tuple[int, str]:
        out, _ = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, out


def synthetic_log(path: Path, n: int, spacing_s: float) -> Path:
    """Topics a (HeadState) and b (DepthImage) alternating; ``stamp`` = the index."""
    with LogWriter(path) as log:
        for i in range(n):
            log_time = T0 + int(i * spacing_s * 1e9)
            if i % 2 == 0:
                log.write_message("a", HeadState(stamp=i, pan=i, tilt=0.0), i, i, log_time)
            else:
                frame = np.full((84, 84), i, np.float32)
                msg = DepthImage(stamp=i, depth=frame, mask=np.zeros((84, 84), np.uint8))
                log.write_message("b", msg, i, i, log_time)
    return path


def _recorded(path: Path) -> int:
    """Messages already readable in a log that is still being written."""
    try:
        return LogReader(path).info().message_count
    except LogError:  # not created yet, or still inside its header
        return 0


def test_sigkilled_recorder_loses_under_a_second_and_the_rest_plays(
    hub, publisher, make_node, tmp_path
):
    pub = publisher(rate=100.0)
    path = tmp_path / "killed.mcap"
    recorder = Cli(hub, tmp_path, "record", "-o", str(path))
    recorder.wait_for_stderr("recording all topics")
    deadline = time.monotonic() + 20
    while _recorded(path) < 100:  # chunks on disk already (a loaded machine starts slowly)
        assert time.monotonic() < deadline, recorder.stderr()
        time.sleep(0.1)
    time.sleep(0.7)  # and kill it in the middle of the next chunk
    killed_at = time.time()
    recorder.proc.send_signal(signal.SIGKILL)
    recorder.finish()

    info = LogReader(path).info()
    assert info.truncated and info.topics["head/state"].count >= 100, (info, recorder.stderr())
    assert killed_at - info.end_s < 1.0 + 0.2, "lost more than about one second"
    result = subprocess.run(
        [sys.executable, "-m", "egoseek.logs.cli", "log", "info", str(path), "--json"],
        capture_output=True, text=True, env=hub.env, timeout=30,
    )  # fmt: skip
    assert result.returncode == 0 and json.loads(result.stdout)["truncated"] is True
    assert "truncated" in result.stderr and "Traceback" not in result.stderr

    pub.stop()  # from here on, only the replay speaks on head/state
    recovered = [m.decode().pan for m in LogReader(path).messages(topics=["head/state"])]
    listener = make_node("listener")
    heard: list[float] = []
    listener.subscribe("head/state", HeadState, lambda m: heard.append(m.pan), queue=1000)
    player = Cli(hub, tmp_path, "play", str(path), "--rate", "5", *DELAY)
    listener.spin_until(lambda: len(heard) >= len(recovered), timeout=30)
    code, _ = player.finish()
    assert code == 0, player.stderr()
    assert "truncated" in player.stderr()
    assert heard == recovered, (len(heard), len(recovered), player.stderr())


def test_record_play_record_gives_the_same_payloads(hub, publisher, tmp_path):
    pub = publisher(rate=100.0)
    first = tmp_path / "first.mcap"
    topics = ("head/state", "camera/depth")
    code, _ = Cli(hub, tmp_path, "record", "-o", str(first), "--duration", "1.5", *topics).finish()
    assert code == 0
    pub.stop()
    result = subprocess.run(
        [sys.executable, "-m", "egoseek.logs.cli", "log", "info", str(first), "--json"],
        capture_output=True, text=True, env=hub.env, timeout=30,
    )  # fmt: skip
    info = json.loads(result.stdout)
    assert info["truncated"] is False and 0.8 < info["duration_s"] <= 2.0
    assert info["topics"]["head/state"]["type"] == "egoseek/HeadState"
    assert info["topics"]["camera/depth"]["count"] >= 5

    second = tmp_path / "second.mcap"
    # all topics: the player's appear only after the recorder started
    recorder = Cli(hub, tmp_path, "record", "-o", str(second))
    recorder.wait_for_stderr("recording all topics")
    code, _ = Cli(hub, tmp_path, "play", str(first), "--rate", "8", *DELAY).finish()
    assert code == 0
    time.sleep(0.3)
    recorder.proc.send_signal(signal.SIGINT)  # Ctrl-C: a clean stop with a footer
    code, _ = recorder.finish()
    assert code == 0, recorder.stderr()

    replayed = LogReader(second)
    assert not replayed.truncated and set(replayed.info().topics) == set(topics)
    for topic in topics:
        original = [
            (m.data, m.publish_time_ns, m.sequence) for m in LogReader(first).messages([topic])
        ]
        again = [(m.data, m.publish_time_ns, m.sequence) for m in replayed.messages([topic])]
        assert again == original, topic
    compare = subprocess.run(
        [sys.executable, "-m", "egoseek.logs.cli", "log", "compare", str(first), str(second),
         "--topic", "head/state"],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert compare.returncode == 0, compare.stdout + compare.stderr


def test_play_keeps_cross_topic_order_for_a_slow_subscriber_and_follows_clock(
    hub, make_node, tmp_path
):
    n, spacing = 60, 0.01
    path = synthetic_log(tmp_path / "log.mcap", n, spacing)
    slow = make_node("slow")
    got: list[tuple[float, str, float]] = []

    def on(topic: str):
        def callback(msg) -> None:
            got.append((time.monotonic(), topic, msg.stamp))
            time.sleep(0.004)  # slower than the replay's 2.5 ms between messages at rate 4

        return callback

    slow.subscribe("a", HeadState, on("a"), queue=1000)  # every message, however slow
    slow.subscribe("b", DepthImage, on("b"), queue=1000)
    follower = make_node("follower", use_sim_time=True)
    clocks: list[float] = []
    follower.subscribe("/clock", Clock, lambda m: clocks.append(m.stamp))

    done = threading.Event()  # the follower spins in a thread of its own, the slow node here
    following = threading.Thread(target=follower.spin_until, args=(done.is_set, 60))
    following.start()
    player = Cli(hub, tmp_path, "play", str(path), "--rate", "4", "--clock", "--json", *DELAY)
    try:
        slow.spin_until(lambda: len(got) >= n, timeout=30)
        code, out = player.finish()
    finally:
        done.set()
        following.join()
    assert code == 0, player.stderr()
    assert [stamp for _, _, stamp in got] == list(range(n)), (got, player.stderr())
    assert [topic for _, topic, _ in got] == ["a", "b"] * (n // 2)
    stats = json.loads(out)
    assert stats["messages"] == n and stats["clock_messages"] > 0
    assert "lag" in player.stderr()

    assert clocks, "no /clock received"
    assert clocks == sorted(clocks)
    assert T0 * 1e-9 <= clocks[0] and clocks[-1] <= T0 * 1e-9 + (n - 1) * spacing + 1e-6
    assert follower.now() >= T0 * 1e-9


def test_play_rate_topics_start_and_loop(hub, make_node, tmp_path):
    n, spacing = 40, 0.02
    path = synthetic_log(tmp_path / "log.mcap", n, spacing)
    listener = make_node("listener")
    got: list[tuple[float, str, float]] = []
    listener.subscribe("a", HeadState, lambda m: got.append((time.monotonic(), "a", m.stamp)),
                       queue=1000)  # fmt: skip
    listener.subscribe("b", DepthImage, lambda m: got.append((time.monotonic(), "b", m.stamp)),
                       queue=1000)  # fmt: skip

    # original timing (rate 1): the 0.78 s of the log take at least that long to arrive
    player = Cli(hub, tmp_path, "play", str(path), *DELAY)
    listener.spin_until(lambda: len(got) >= n, timeout=30)
    assert player.finish()[0] == 0
    assert [stamp for _, _, stamp in got] == list(range(n)), (got, player.stderr())
    assert got[-1][0] - got[0][0] >= 0.9 * (n - 1) * spacing

    # --topics a --start 0.4 --loop at rate 4: only a, from message 20 on, over and over
    got.clear()
    player = Cli(hub, tmp_path, "play", str(path), "--topics", "a", "--start", "0.4", "--loop",
                 "--rate", "4", *DELAY)  # fmt: skip
    listener.spin_until(lambda: len(got) >= 25, timeout=30)
    player.proc.send_signal(signal.SIGINT)
    code, _ = player.finish()
    assert code == 0 and "played" in player.stderr()
    stamps = [stamp for _, _, stamp in got]
    assert {topic for _, topic, _ in got} == {"a"}
    assert stamps[:20] == list(range(20, 40, 2)) * 2, (stamps, player.stderr())

    result = subprocess.run(
        [sys.executable, "-m", "egoseek.logs.cli", "play", str(path), "--topics", "nope"],
        capture_output=True, text=True, env=hub.env, timeout=30,
    )  # fmt: skip
    assert result.returncode == 2 and "no topic nope" in result.stderr


def test_replay_launch_file_plays_and_records(tmp_path):
    """launch/replay.yaml: the player and recorder nodes in a launched graph of their own."""
    log = synthetic_log(tmp_path / "log.mcap", 40, 0.01)
    out = tmp_path / "replayed.mcap"
    result = subprocess.run(
        [sys.executable, "-m", "egoseek", "launch", "launch/replay.yaml", "--isolated",
         f"log:={log}", "rate:=2", "record:=true", f"out:={out}", "delay:=1.5"],
        capture_output=True, text=True, timeout=60, cwd=Path(__file__).parent.parent,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert "required node player exited" in result.stdout + result.stderr
    info = LogReader(out).info()
    assert not info.truncated and info.topics["/clock"].count > 0
    for topic in ("a", "b"):
        original = [m.data for m in LogReader(log).messages([topic])]
        assert [m.data for m in LogReader(out).messages([topic])] == original


def test_recorder_node_records_named_topics_for_its_duration(hub, publisher, spawn_node, tmp_path):
    publisher(rate=100.0)
    path = tmp_path / "node.mcap"
    params = {"path": str(path), "topics": "camera/depth", "duration": 1.5}
    recorder = spawn_node("egoseek.nodes.recorder", name="recorder", params=params)
    assert recorder.wait(timeout=30) == 0, recorder.output()
    info = LogReader(path).info()
    assert not info.truncated and set(info.topics) == {"camera/depth"}, recorder.output()
    assert info.topics["camera/depth"].count >= 3
    (first, *_) = LogReader(path).messages()
    assert first.decode().depth.shape == (84, 84)
