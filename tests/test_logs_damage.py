"""Complete logs with flipped bytes (issue 15, part 6), real MCAP files and the real CLI: `log
info` names the damaged chunk (where, how many messages) and exits 1, reading and `play` leave it
out with a warning, the intact chunks are all there, and no damaged file gives a traceback."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import SeekingReader
from test_logs_graph import Cli

from egoseek.logs import LogReader, LogWriter
from egoseek.messages import HeadState

PER_CHUNK = 20
CHUNKS = 5


def write_log(path: Path, compression: str) -> Path:
    """``CHUNKS`` chunks of ``PER_CHUNK`` HeadState messages (pan = index)."""
    with LogWriter(path, compression=compression, chunk_size=10**9) as log:
        for i in range(CHUNKS * PER_CHUNK):
            log.write_message("head/state", HeadState(stamp=i, pan=i, tilt=0.0), i, i, 10**9 * i)
            if i % PER_CHUNK == PER_CHUNK - 1:
                log.flush()
    return path


def flip_inside_chunk(path: Path, number: int, seed: int = 0) -> None:
    """Flip bytes in the middle of chunk ``number`` (1-based, file order)."""
    with open(path, "rb") as f:
        chunks = sorted(
            SeekingReader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset
        )
    chunk = chunks[number - 1]
    data = bytearray(path.read_bytes())
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    for i in random.Random(seed).sample(range(middle - 8, middle + 8), 4):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))


def log_cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "egoseek.logs.cli", *args],
        capture_output=True, text=True, timeout=60, env=env,
    )  # fmt: skip


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_a_flipped_chunk_is_named_by_log_info_and_left_out_of_reading(tmp_path, compression):
    path = write_log(tmp_path / "run.mcap", compression)
    assert LogReader(path).damaged() == []
    flip_inside_chunk(path, 3)
    damaged = LogReader(path).damaged()
    assert [(c.number, c.messages) for c in damaged] == [(3, PER_CHUNK)]
    pans = [m.decode().pan for m in LogReader(path).messages()]
    lost = range(2 * PER_CHUNK, 3 * PER_CHUNK)
    assert pans == [float(i) for i in range(CHUNKS * PER_CHUNK) if i not in lost]

    result = log_cli("log", "info", str(path))
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    [line] = [x for x in result.stderr.splitlines() if "damaged" in x]
    offset = damaged[0].offset
    assert f"chunk 3 at byte {offset} ({PER_CHUNK} messages" in line, line
    assert "1 DAMAGED" in result.stdout
    as_json = json.loads(log_cli("log", "info", "--json", str(path)).stdout)
    assert as_json["damaged_chunks"][0]["offset"] == offset


def test_play_skips_the_damaged_chunk_with_a_warning(hub, make_node, tmp_path):
    path = write_log(tmp_path / "run.mcap", "zstd")
    flip_inside_chunk(path, 2)
    listener = make_node("listener")
    heard: list[float] = []
    listener.subscribe("head/state", HeadState, lambda m: heard.append(m.pan), queue=1000)
    player = Cli(hub, tmp_path, "play", str(path), "--rate", "20", "--delay", "1")
    expected = CHUNKS * PER_CHUNK - PER_CHUNK
    listener.spin_until(lambda: len(heard) >= expected, timeout=60)
    code, _ = player.finish()
    assert code == 0, player.stderr()
    assert "warning: skipping" in player.stderr() and "chunk 2 at byte" in player.stderr()
    assert all(not PER_CHUNK <= pan < 2 * PER_CHUNK for pan in heard)
    assert len(heard) == expected


def test_random_damage_never_gives_a_traceback(tmp_path):
    """Bytes flipped anywhere (header, chunks, indexes, summary, footer) and files cut at random
    places: `log info` answers in lines, exit 0, 1 or 2, never a traceback."""
    good = write_log(tmp_path / "good.mcap", "zstd").read_bytes()
    rng = random.Random(7)
    for trial in range(12):
        data = bytearray(good)
        if trial % 3 == 2:
            data = data[: rng.randrange(8, len(data))]
        else:
            for i in rng.sample(range(len(data)), 6):
                data[i] ^= rng.randrange(1, 256)
        path = tmp_path / f"bad-{trial}.mcap"
        path.write_bytes(bytes(data))
        result = log_cli("log", "info", str(path))
        assert "Traceback" not in result.stderr, (trial, result.stderr)
        assert result.returncode in (0, 1, 2), (trial, result.returncode, result.stderr)
