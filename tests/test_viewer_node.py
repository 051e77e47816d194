"""The viewer node in a real graph, and the RunView book-keeping it runs on (real messages)."""

from __future__ import annotations

import signal

import imageio.v2 as imageio
import numpy as np
import pytest
from PIL import Image

from egoseek.messages import BodyPose, CharacterPose, DepthImage, Empty, EpisodeStatus, Plan
from egoseek.motion import make_generator
from egoseek.viewer.run_view import LiveOutput, RunView

TARGET = np.array([6.0, 2.0, 0.4])


def walk(steps: int, episode: int = 1) -> list[tuple[str, object]]:
    """The messages of a biped walking +x from (4, 5.5): what the pipeline publishes, in order."""
    mg = make_generator("biped")
    start = np.array([4.0, 5.5, 0.0, mg.camera_height, 0.0, 0.0])
    plan = np.array([start + [0.1 * i, 0, 0, 0, 0, 0] for i in range(steps + 1)])
    mg.reset(start)
    chunk = mg.generate(plan, M=steps)
    depth = np.linspace(0.2, 1.0, 84 * 84, dtype=np.float32).reshape(84, 84)
    mask = np.zeros((84, 84), np.uint8)
    mask[40:44, 40:44] = 1
    out: list[tuple[str, object]] = [("plan", Plan(0.0, plan, np.zeros((steps, 5), np.float32),
                                                   1, steps, episode, 0))]  # fmt: skip
    for i in range(steps):
        x, y, yaw, height = chunk.roots[i]
        step = i + 1
        out.append(("character/pose", CharacterPose(
            0.0, "biped", chunk.joints[i].astype(np.float32), list(mg.joint_names),
            np.asarray(mg.parents, np.int32), chunk.roots[i], 0.0, 0.0, chunk.contacts[i],
            episode, step)))  # fmt: skip
        out.append(("body/pose", BodyPose(0.0, x, y, yaw, height, episode, step)))
        pose = np.eye(4)
        pose[:3, 3] = (x, y, height)
        out.append(("camera/depth", DepthImage(0.0, depth, mask, pose, 0.0, 0.0, episode, step)))
        state = "success" if step == steps else "running"
        status = EpisodeStatus(0.0, episode, step, state, state == "success", target=TARGET,
                               path_length=0.1 * step)  # fmt: skip
        out.append(("episode/status", status))
    return out


BAD = [  # what a broken publisher could send: the viewer logs and drops each
    (
        "character/pose",
        CharacterPose(0.0, "biped", np.zeros((5, 3), np.float32), ["a"] * 5, np.zeros(3, np.int32)),
    ),  # fmt: skip
    ("plan", Plan(0.0, np.full((3, 6), np.nan), np.zeros((2, 5), np.float32))),
    ("camera/depth", DepthImage(0.0, np.ones((84, 84), np.float32), np.zeros((8, 8), np.uint8))),
]
TYPES = {"character/pose": CharacterPose, "body/pose": BodyPose, "plan": Plan,
         "camera/depth": DepthImage, "episode/status": EpisodeStatus}  # fmt: skip


@pytest.mark.timeout(120)
def test_the_node_writes_video_and_summary_and_survives_bad_messages(
    spawn_node, make_node, tmp_path
):
    video = tmp_path / "view.mp4"
    viewer = spawn_node("egoseek.nodes.viewer", name="viewer",
                        params={"video": str(video), "fps": 20.0})  # fmt: skip
    probe = make_node("probe")
    probe.client("viewer/ready", Empty, Empty).call(Empty(), timeout=90)  # after the set-up
    viewer.wait_for_output("viewer ready", timeout=10)
    pubs = {topic: probe.publisher(topic, kind) for topic, kind in TYPES.items()}
    probe.spin_until(lambda: False, timeout=1.0)  # the viewer connects to the new publishers
    for topic, msg in BAD + walk(12):
        pubs[topic].publish(msg)
        probe.spin_until(lambda: False, timeout=0.06)  # about one step per frame at 20 fps
    viewer.wait_for_output("dropped a character/pose message", timeout=10)
    probe.spin_until(lambda: False, timeout=0.5)
    viewer.send_signal(signal.SIGINT)
    assert viewer.wait(timeout=60) == 0, viewer.output()
    log = viewer.output()
    assert "has 5 joints but 3 parents" in log
    assert "dropped a plan message" in log and "dropped a camera/depth message" in log
    reader = imageio.get_reader(video)
    frames = [f for f in reader.iter_data()]
    reader.close()
    assert len(frames) >= 5 and frames[-1].shape == (360, 1000, 3), log
    with Image.open(tmp_path / "view-summary.png") as summary:
        assert summary.format == "PNG" and summary.width > 600


def test_the_node_without_paths_has_nothing_to_draw_and_says_it_is_ready(spawn_node, make_node):
    viewer = spawn_node("egoseek.nodes.viewer", name="viewer")
    probe = make_node("probe")
    probe.client("viewer/ready", Empty, Empty).call(Empty(), timeout=30)
    assert "nothing to draw" in viewer.wait_for_output("nothing to draw", timeout=10)
    viewer.send_signal(signal.SIGINT)
    assert viewer.wait(timeout=30) == 0


def test_the_node_refuses_an_output_it_could_not_write(spawn_node, tmp_path):
    viewer = spawn_node("egoseek.nodes.viewer", name="viewer",
                        params={"video": str(tmp_path / "view.gif")})  # fmt: skip
    assert viewer.wait(timeout=60) == 2
    assert "video" in viewer.output() and "must end in .mp4" in viewer.output()


def feed(view: RunView, messages) -> None:
    handlers = view.handlers()
    for topic, msg in messages:
        handlers[topic](msg)


def test_run_view_keeps_each_episode_up_to_its_verdict():
    view = RunView()
    first = walk(6, episode=1)
    feed(view, first)
    late = [(t, m) for t, m in walk(8, episode=1)[-8:] if t in ("character/pose", "body/pose")]
    feed(view, late)  # poses of steps 7, 8 played out after the camera said "success" at 6
    track = view.tracks[1]
    assert (track.state, track.steps, view.finished) == ("success", 6, 1)
    assert len(track.path) == 6 and view.pose.step == 6
    np.testing.assert_allclose(track.target, TARGET)
    feed(view, walk(3, episode=2)[:4])  # the next episode starts
    assert view.episode() == 2 and view.tracks[2].state == "running"
    assert view.caption(view.pose, view.tracks[2]).startswith("episode 2   step 1   running")


@pytest.mark.parametrize(("index", "words"), [(0, "5 joints but 3 parents"),
                                              (1, "plan states must be"),
                                              (2, "mask (8, 8) != depth (84, 84)")])  # fmt: skip
def test_run_view_refuses_bad_messages_and_keeps_what_it_had(index, words):
    view = RunView()
    feed(view, walk(2))
    before = (view.pose, view.plan, view.depth)
    topic, msg = BAD[index]
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
        feed(view, [(topic, msg)])
    assert (view.pose, view.plan, view.depth) == before


def test_the_video_ends_on_the_last_state_even_if_the_timer_never_ticked(tmp_path):
    from egoseek.sim import make_home

    view = RunView()
    output = LiveOutput(view, make_home(seed=0), tmp_path / "v.mp4", tmp_path / "s.png", fps=5)
    feed(view, walk(3))  # a run that ends before the first tick
    output.close()
    assert output.writer.frames == 1
    with imageio.get_reader(tmp_path / "v.mp4") as reader:
        assert len([frame for frame in reader.iter_data()]) == 1
    idle = LiveOutput(RunView(), make_home(seed=0), tmp_path / "w.mp4", None, fps=5)
    idle.close()  # nothing happened: nothing to show
    assert idle.writer.frames == 0
