"""`egoseek log export --foxglove`: a real log (CameraSim's renders, the biped's poses) exported and
read back with mcap and the foxglove-sdk's own protobuf schemas; the conversions' frames against
the renderer's camera pose; the layout against the channels; bad inputs through the CLI."""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from foxglove_logs import STEPS, UNKNOWN, write_run_log
from mcap.reader import make_reader

from egoseek.foxglove.client import decoder, sdk_schema, stamp
from egoseek.foxglove.convert import CHANNELS, OPTICAL, PROGRESS, Converter, head_rotation
from egoseek.foxglove.export import export_foxglove
from egoseek.foxglove.layout import LAYOUT_PATH, layout_topics, load_layout
from egoseek.logs import LogReader
from egoseek.messages import CharacterPose, Log, Plan

REPO = Path(__file__).resolve().parents[1]


def egoseek(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "egoseek", *args], capture_output=True,
                          text=True, timeout=timeout)  # fmt: skip


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The log, its export (raw channels kept) and the messages read back from the export."""
    tmp = tmp_path_factory.mktemp("foxglove")
    log = tmp / "run.mcap"
    made = write_run_log(log)
    before = hashlib.sha256(log.read_bytes()).hexdigest()
    report = export_foxglove(log, tmp / "run.foxglove.mcap")
    read: dict[str, list] = {}
    with open(tmp / "run.foxglove.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            read.setdefault(channel.topic, []).append((schema, channel, message))
    return {"tmp": tmp, "log": log, "made": made, "report": report, "read": read,
            "summary": summary, "before": before}  # fmt: skip


def decoded(run, topic: str) -> list:
    return [decoder(schema.name)(m.data) for schema, _, m in run["read"][topic]]


def test_every_foxglove_channel_uses_the_sdks_schema_and_the_raw_log_is_untouched(run):
    assert hashlib.sha256(run["log"].read_bytes()).hexdigest() == run["before"]
    assert set(CHANNELS) <= set(run["read"]), sorted(run["read"])
    for topic, (cls, _) in CHANNELS.items():
        schema, channel, _ = run["read"][topic][0]
        assert channel.message_encoding == "protobuf"
        assert (schema.name, schema.encoding) == (f"foxglove.{cls.__name__}", "protobuf")
        assert schema.data == sdk_schema(schema.name).data, topic
    assert run["report"].missing == {} and run["report"].bad == {}


def test_images_decode_to_the_recorded_arrays(run):
    frames = run["made"]["sent"]["camera/depth"]
    depths, masks = decoded(run, "/camera/depth"), decoded(run, "/camera/mask")
    assert len(depths) == len(masks) == len(frames) == STEPS
    for frame, depth, mask in zip(frames, depths, masks, strict=True):
        assert (depth.encoding, depth.frame_id, depth.step) == ("32FC1", "camera", 84 * 4)
        metres = np.frombuffer(depth.data, "<f4").reshape(depth.height, depth.width)
        assert np.array_equal(metres, frame.depth * np.float32(5.0))  # the float32 frame, in m
        assert stamp(depth.timestamp) == pytest.approx(frame.stamp, abs=1e-6)
        assert mask.encoding == "mono8"
        pixels = np.frombuffer(mask.data, np.uint8).reshape(84, 84)
        assert np.array_equal(pixels, np.where(frame.mask > 0, 255, 0))
    [calibration, *_] = decoded(run, "/camera/calibration")
    assert calibration.K[0] == pytest.approx(42.0) and calibration.frame_id == "camera"


def _matrix(tf) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    m = np.eye(4)
    q = tf.rotation
    m[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    m[:3, 3] = [tf.translation.x, tf.translation.y, tf.translation.z]
    return m


def test_transforms_form_one_tree_that_places_the_camera_where_it_rendered(run):
    parents: dict[str, set[str]] = {}
    latest: dict[str, object] = {}
    for message in decoded(run, "/tf"):
        for tf in message.transforms:
            parents.setdefault(tf.child_frame_id, set()).add(tf.parent_frame_id)
            latest[tf.child_frame_id] = tf
    assert parents == {"body": {"world"}, "head": {"body"}, "camera": {"head"}}
    # the chain world -> body -> head -> camera is the renderer's camera pose of the last
    # frame (its head angles are the last head/state's), in the optical convention
    chain = _matrix(latest["body"]) @ _matrix(latest["head"]) @ _matrix(latest["camera"])
    optical = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
    camera_pose = run["made"]["sent"]["camera/depth"][-1].camera_pose
    assert np.allclose(chain[:3, :3], camera_pose[:3, :3] @ optical, atol=1e-9)
    assert np.allclose(chain[:3, 3], camera_pose[:3, 3], atol=1e-9)


def test_the_scene_entity_carries_the_home_mesh_once(run):
    [update] = decoded(run, "/scene/home")
    [entity] = update.entities
    assert (entity.id, entity.frame_id) == ("home", "world")
    [triangles] = entity.triangles
    points = np.array([[p.x, p.y, p.z] for p in triangles.points])
    mesh = run["made"]["scene"].mesh
    assert np.allclose(points, np.asarray(mesh.triangles).reshape(-1, 3))
    assert len(triangles.colors) == len(points)
    assert run["report"].scene == "home seed 0"
    # the body, the frustum, the plan and the target are entities too
    [body] = decoded(run, "/scene/body")[-1].entities
    assert body.frame_id == "body" and body.frame_locked and body.cylinders
    [frustum] = decoded(run, "/scene/frustum")[-1].entities
    assert frustum.frame_id == "camera" and len(frustum.lines[0].points) == 5
    [plan] = decoded(run, "/scene/plan")[0].entities
    xy = [(p.x, p.y) for p in plan.lines[0].points]
    assert np.allclose(xy, run["made"]["plan"][:, :2])
    [target] = decoded(run, "/scene/target")[-1].entities
    status = run["made"]["sent"]["episode/status"][-1]
    assert target.spheres[0].pose.position.x == pytest.approx(status.target[0])
    [character] = decoded(run, "/scene/character")[-1].entities
    pose = run["made"]["sent"]["character/pose"][-1]
    bones = [(int(p), j) for j, p in enumerate(pose.parents) if p >= 0]
    assert list(character.lines[0].indices) == [i for bone in bones for i in bone]
    joints = np.array([[p.x, p.y, p.z] for p in character.lines[0].points])
    assert np.allclose(joints, pose.joints, atol=1e-6)


def test_plots_and_logs_carry_the_episode_and_the_nodes(run):
    progress = decoded(run, "/episode/progress")
    names = [j.name for j in progress[-1].joints]
    assert names == list(PROGRESS)
    status = run["made"]["sent"]["episode/status"][-1]
    assert progress[-1].joints[0].position == pytest.approx(status.distance_to_target)
    assert progress[-1].joints[2].position == status.step
    head = decoded(run, "/head/joints")
    assert [j.name for j in head[-1].joints] == ["pan", "tilt"]
    [log] = decoded(run, "/rosout")
    assert (log.message, log.name, log.line) == ("camera ready: home-0", "camera", 7)


def test_raw_channels_are_kept_beside_and_an_unknown_type_stays_raw(run):
    out = LogReader(run["tmp"] / "run.foxglove.mcap")
    original = LogReader(run["log"])
    for topic in original.info().topics:
        assert [m.data for m in out.messages([topic])] == [
            m.data for m in original.messages([topic])
        ], topic
    assert out.info().topics["vendor/widget"].type == UNKNOWN
    assert "unknown to this build: kept raw" in run["report"].unconverted["vendor/widget"]
    assert "no Foxglove view" in run["report"].unconverted["head/command"]
    # the derived file still decodes as egoseek's own where it is raw
    assert next(out.messages(["body/pose"])).decode().x == run["made"]["sent"]["body/pose"][0].x


def test_only_foxglove_leaves_the_raw_channels_out(run):
    path = run["tmp"] / "only.mcap"
    report = export_foxglove(run["log"], path, only_foxglove=True)
    topics = set(LogReader(path).info().topics)
    assert topics == set(CHANNELS) and report.raw == {}
    assert "left out (--only-foxglove)" in report.unconverted["vendor/widget"]


def test_a_log_without_some_topics_exports_what_it_can_and_lists_what_is_missing(tmp_path):
    log = tmp_path / "camera-only.mcap"
    write_run_log(log, topics={"camera/depth", "head/state"})
    report = export_foxglove(log, tmp_path / "out.mcap", only_foxglove=True)
    assert set(report.foxglove) >= {"/camera/depth", "/camera/mask", "/tf", "/head/joints"}
    assert report.missing["/scene/plan"] == ["plan"]
    assert report.missing["/tf"] == ["body/pose"]  # placed from the camera frames instead
    assert "no episode/status" in report.missing["/scene/home"][0]
    result = egoseek("log", "export", str(log), "--foxglove", "-o", str(tmp_path / "cli.mcap"))
    assert result.returncode == 0, result.stderr
    assert "missing: /scene/plan (needs plan)" in result.stderr
    assert f"with the layout {LAYOUT_PATH}" in result.stderr


def test_the_scene_can_be_named_when_the_log_does_not_say(tmp_path):
    log = tmp_path / "no-status.mcap"
    write_run_log(log, topics={"camera/depth", "body/pose"})
    report = export_foxglove(log, tmp_path / "a.mcap", scene="0")
    assert report.scene == "home seed 0" and "/scene/home" in report.foxglove
    report = export_foxglove(log, tmp_path / "b.mcap", scene=str(tmp_path / "moved.glb"))
    assert "cannot build the scene" in report.missing["/scene/home"][0]


def test_cli_json_and_bad_inputs(run, tmp_path, capsys):
    from egoseek.cli import main as cli_main

    out = tmp_path / "x.mcap"
    result = egoseek("log", "export", str(run["log"]), "--foxglove", "-o", str(out), "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["foxglove"]["/camera/depth"] == STEPS and report["layout"] == str(LAYOUT_PATH)
    assert report["speedup"] > 0 and report["log_duration_s"] == pytest.approx(0.6, abs=0.05)
    not_mcap = tmp_path / "notes.mcap"
    not_mcap.write_text("hello")
    cases = [
        ((str(run["log"]), "--foxglove", "-o", str(out)), "already exists; choose another name"),
        ((str(run["log"]), "--foxglove", "-o", str(run["log"]), "--overwrite"), "is the log being"),
        ((str(not_mcap), "--foxglove"), "is not an MCAP file"),
        ((str(tmp_path / "none.mcap"), "--foxglove"), "no such file"),
        ((str(run["log"]), "-o", str(tmp_path / "y.mcap")), "--foxglove"),
        ((str(run["log"]), "--foxglove", "-o", str(tmp_path / "nodir" / "y.mcap")), "no folder"),
    ]
    for args, words in cases:  # the same CLI in this process (a process each costs ~1 s)
        capsys.readouterr()
        code = cli_main(["log", "export", *args])
        err = capsys.readouterr().err
        assert code == 2 and words in err, (args, err)
        assert err.count("\n") == 1 and err.startswith("error: "), err
    assert not list(tmp_path.glob("*.partial")) and not (tmp_path / "y.mcap").exists()


# -- the conversions on their own ----------------------------------------------------------------


def test_head_rotation_and_the_optical_frame_match_the_renderers_convention():
    from scipy.spatial.transform import Rotation

    from egoseek.sim.render import camera_pose_from_state

    yaw, tilt, pan = 0.4, -0.3, 0.7
    world = camera_pose_from_state(np.array([1.0, 2.0, yaw, 1.5, tilt, pan]))
    head = Rotation.from_euler("z", yaw) * Rotation.from_quat(head_rotation(pan, tilt))
    assert np.allclose(head.as_matrix(), world[:3, :3], atol=1e-12)
    optical = Rotation.from_quat(OPTICAL).as_matrix()
    assert np.allclose(optical @ [0, 0, 1], [1, 0, 0])  # the image's +Z looks along +X
    assert np.allclose(optical @ [0, 1, 0], [0, 0, -1])  # its rows go down


def test_messages_the_conversions_cannot_draw_are_refused_by_name():
    converter = Converter()
    bad_skeleton = CharacterPose(1.0, "biped", np.zeros((3, 3), np.float32), ["a", "b", "c"],
                                 np.array([-1, 0], np.int32))  # fmt: skip
    with pytest.raises(ValueError, match="3 joints but 2 parents"):
        converter.convert("character/pose", bad_skeleton, 0)
    states = np.zeros((4, 6))
    states[2, 0] = math.nan
    with pytest.raises(ValueError, match="states is not finite"):
        converter.convert("plan", Plan(1.0, states, np.zeros((3, 5), np.float32)), 0)
    assert converter.convert("plan", Log(1.0, 20, "a Log where a Plan goes"), 0) == []
    levels = [converter.convert("rosout", Log(1.0, n, "x"), 0)[0].message for n in (10, 30, 50)]
    assert [decoder("foxglove.Log")(m.encode()).level for m in levels] == [1, 3, 5]


def test_the_shipped_layout_reads_only_foxglove_channels_we_write():
    assert LAYOUT_PATH == REPO / "docs" / "foxglove" / "egoseek-layout.json"
    topics = layout_topics()
    assert set(topics) <= set(CHANNELS), set(topics) - set(CHANNELS)
    assert {"/camera/depth", "/camera/mask", "/tf", "/scene/home", "/rosout"} <= set(topics)
    layout = load_layout()
    labels = {
        p["value"]: p["label"] for c in layout["configById"].values() for p in c.get("paths", [])
    }
    assert labels["/episode/progress.joints[0].position"].startswith(PROGRESS[0].replace("_", " "))
    assert labels["/episode/progress.joints[1].position"] == PROGRESS[1]
    panels = json.dumps(layout["layout"])
    assert all(panel in panels for panel in layout["configById"])  # every panel is placed
