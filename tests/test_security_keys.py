"""``egoseek keys``: key folders as a user makes them, and every way a folder can be wrong."""

import json
import os
import shutil
import subprocess
import sys

import pytest
import zmq.auth

from egoseek.runtime import keys


def _egoseek(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "egoseek", *args], capture_output=True, text=True, timeout=60
    )


def test_generate_authorize_list_as_a_robot_and_a_station_would(tmp_path):
    robot, station = tmp_path / "robot", tmp_path / "station"
    made = _egoseek("keys", "generate", str(robot), "--name", "robot", "--json")
    assert made.returncode == 0, made.stderr
    info = json.loads(made.stdout)
    assert info["name"] == "robot" and len(info["public_key"]) == 40
    assert robot.stat().st_mode & 0o777 == 0o700
    assert (robot / "robot.key_secret").stat().st_mode & 0o777 == 0o600
    assert (robot / "authorized" / "robot.key").exists()
    text = _egoseek("keys", "generate", str(station), "--name", "station")
    assert text.returncode == 0 and "never copy it anywhere" in text.stdout
    # the folders trade public keys; the station joins the robot's hub
    assert _egoseek("keys", "authorize", str(robot), str(station / "station.key")).returncode == 0
    joined = _egoseek("keys", "authorize", str(station), str(robot / "robot.key"), "--hub")
    assert joined.returncode == 0 and "the hub" in joined.stdout
    listed = json.loads(_egoseek("keys", "list", str(station), "--json").stdout)
    assert listed["hub"] == {
        "fingerprint": info["fingerprint"],
        "file": str(station / "hub.key"),
        "name": "robot",
    }
    assert [a["file"] for a in listed["authorized"]] == ["robot.key", "station.key"]
    # mistakes get one line and exit 2
    again = _egoseek("keys", "generate", str(robot))
    secret = _egoseek("keys", "authorize", str(robot), str(station / "station.key_secret"))
    for run, text in ((again, "already holds a key pair"), (secret, "never the .key_secret")):
        assert run.returncode == 2 and text in run.stderr
        assert run.stderr.count("\n") == 1 and "Traceback" not in run.stderr


def test_a_folder_that_could_leak_or_admit_strangers_is_refused(tmp_path):
    folder = tmp_path / "k"
    mine = keys.generate(folder, "me")
    assert keys.load(folder).public == mine.public
    secret = folder / "me.key_secret"
    os.chmod(secret, 0o644)
    with pytest.raises(keys.KeysError, match=f"mode 0644.*Fix: chmod 600 {secret}"):
        keys.load(folder)
    os.chmod(secret, 0o600)
    os.chmod(folder / "authorized", 0o777)
    with pytest.raises(keys.KeysError, match="anyone could admit a key. Fix: chmod 700"):
        keys.load(folder)
    os.chmod(folder / "authorized", 0o700)
    (folder / "authorized" / "me.key").unlink()
    with pytest.raises(keys.KeysError, match="own key .* is not in"):
        keys.load(folder)
    shutil.copy(folder / "me.key", folder / "authorized")
    other_public, _ = zmq.auth.create_certificates(tmp_path, "other")
    shutil.copy(other_public, folder / "hub.key")
    with pytest.raises(keys.KeysError, match="hub.key names a key that is not in authorized"):
        keys.load(folder)
    (folder / "hub.key").unlink()
    shutil.copy(tmp_path / "other.key_secret", folder / "authorized" / "other.key")
    with pytest.raises(keys.KeysError, match="holds a secret key"):
        keys.load(folder)
    (folder / "authorized" / "other.key").write_text('curve\n    public-key = "short"\n')
    with pytest.raises(keys.KeysError, match="not a 40-character z85 CURVE key"):
        keys.load(folder)
    (folder / "authorized" / "other.key").unlink()
    shutil.copy(tmp_path / "other.key_secret", folder)
    with pytest.raises(keys.KeysError, match="exactly one secret key .*me.key_secret, other"):
        keys.load(folder)
    with pytest.raises(keys.KeysError, match="no key folder at"):
        keys.load(tmp_path / "missing")
    with pytest.raises(keys.KeysError, match="bad key name"):
        keys.generate(tmp_path / "x", "../evil")
