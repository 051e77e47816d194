"""Viewer node: an offscreen video of the running pipeline, and a summary picture.

Subscribes ``character/pose`` (CharacterPose), ``body/pose`` (BodyPose), ``plan`` (Plan),
``camera/depth`` (DepthImage) and ``episode/status`` (EpisodeStatus). At most ``fps`` times a
second, when something changed, it renders the third-person view (home, character, plan, gaze,
target) with the first-person depth beside it and appends it to ``video`` (mp4): frames are
dropped, never queued, so the graph is not slowed. ``summary`` (PNG: each episode's path on the
home's map) is rewritten whenever an episode ends and once more at shutdown. Serves
``viewer/ready`` (Empty -> Empty), answered once the viewer is set up (pyvista's offscreen
window takes seconds on a loaded machine): the replanner waits for it before the first episode
(its ``wait_for``), so the video shows the whole run. With neither path set there is nothing to
draw: it answers at once and idles. The logic is in :mod:`egoseek.viewer.run_view` and
:mod:`egoseek.viewer.frames`.
"""

from dataclasses import dataclass

from egoseek.runtime.node_params import param


@dataclass(frozen=True)
class Params:
    """What the viewer draws, how big and how often, and the scene it draws."""

    video: str = param("", "mp4 to write (empty: no video)")
    summary: str = param(
        "", "PNG summary (empty: beside the video as VIDEO-summary.png, or none without a video)"
    )
    fps: float = param(5.0, "frames rendered per second at most", "(0, inf)")
    width: int = param(640, "third-person view width (pixels)", "[16, inf)")
    height: int = param(
        360, "third-person view height (pixels); the depth panel adds as much", "[16, inf)"
    )
    scene_seed: int = param(0, "the camera node's home seed")
    scene_path: str = param("", "or the camera node's mesh file")


def main() -> None:
    import signal
    from pathlib import Path

    from egoseek.messages import BodyPose, CharacterPose, DepthImage, Empty, EpisodeStatus, Plan
    from egoseek.runtime import Node
    from egoseek.viewer.run_view import LiveOutput, RunView

    node = Node("viewer")
    p = node.params(Params)
    # declared now, answered from spin(): a caller waits until the set-up below is done
    node.service("viewer/ready", Empty, Empty, lambda _request: Empty())
    video = p.video
    summary = p.summary or (str(Path(video).with_suffix("")) + "-summary.png" if video else "")
    if not video and not summary:
        node.log.info("no video or summary path given: nothing to draw")
        node.spin()
        return
    view = RunView()  # subscribed before the slow set-up below: messages wait in the socket
    types = {"character/pose": CharacterPose, "body/pose": BodyPose, "plan": Plan,
             "camera/depth": DepthImage, "episode/status": EpisodeStatus}  # fmt: skip
    for topic, handler in view.handlers().items():
        node.subscribe(topic, types[topic], _dropping_bad(node, topic, handler))
    try:
        output = LiveOutput(view, _scene(p), video or None, summary or None, p.fps,
                            _config(p))  # fmt: skip
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        node.log.error("cannot set up the viewer: %s", exc)
        node.close()
        raise SystemExit(2) from None
    node.timer(p.fps, output.tick)
    node.log.info("viewer ready: %s", ", ".join(f for f in (video, summary) if f))
    node.spin()
    # Finish the files even if the launcher's SIGTERM comes meanwhile (its SIGKILL still ends it).
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    output.close()
    if video:
        node.log.info("video: %s (%d frames)", video, output.writer.frames)
    if summary:
        node.log.info("summary: %s (%d episodes)", summary, len(view.tracks))


def _dropping_bad(node, topic: str, handler):
    """``handler`` that logs and drops a message it refuses (ValueError), naming the topic."""

    def on_message(msg) -> None:
        try:
            handler(msg)
        except ValueError as exc:
            node.log.warning("dropped a %s message: %s", topic, exc)

    return on_message


def _scene(p: Params):
    from egoseek.sim import load_scene, make_home

    return load_scene(p.scene_path) if p.scene_path else make_home(p.scene_seed)


def _config(p: Params):
    from egoseek.viewer.frames import ViewConfig

    return ViewConfig(width=p.width, height=p.height)


if __name__ == "__main__":
    main()
