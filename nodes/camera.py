"""Camera node: the simulated depth + mask camera; owns the scene and the episode.

Subscribes ``body/pose`` (BodyPose) and ``head/state`` (HeadState: frames are rendered from the
*measured* head angles). Publishes ``camera/depth`` (DepthImage) on each new body pose and at
``rate`` Hz (0 = only on poses), and ``episode/status`` (EpisodeStatus) with each frame.
Services: ``camera/render`` (RenderRequest -> RenderReply, any state, no book-keeping),
``episode/reset`` (Empty -> BodyPose: starts a new episode, replies with its start pose; the
first call claims the episode prepared from ``seed`` at start-up) and
``episode/start`` (Empty -> BodyPose: the current episode's start). The logic is in
:class:`egoseek.sim.camera_sim.CameraSim`; a bad message is logged and dropped.
"""

from dataclasses import dataclass

from egoseek.runtime.node_params import param
from egoseek.sim.dimensions import BODY_RADIUS


@dataclass(frozen=True)
class Params:
    """The camera node's scene, target, episode and frame rate."""

    scene_seed: int = param(0, "procedural home seed (used when scene_path is empty)")
    scene_path: str = param("", "a mesh file (.glb/.obj/.ply) instead of a generated home")
    target: str = param("mustard_bottle", "YCB target name")
    placement: str = param("no-cabinets", "where the target may be: no-cabinets | everywhere")
    seed: int = param(0, "the first episode's seed (target placement and start)")
    rate: float = param(
        10.0, "Hz of camera/depth besides one frame per body pose (0: poses only)", "[0, inf)"
    )
    publish_on_pose: bool = param(True, "render and publish a frame for every body pose")
    image_size: int = param(84, "side of the rendered square image (pixels)", "[8, 1024]")
    max_steps: int = param(100, "steps after which an episode times out (0: never)", "[0, inf)")
    success_distance: float = param(0.5, "success radius, body axis to target (m)", "(0, inf)")
    body_radius: float = param(
        BODY_RADIUS,
        "the body's radius for collision counting and collision-free starts (m)",
        "(0, inf)",
    )


def main() -> None:
    from egoseek.messages import (
        BodyPose,
        DepthImage,
        Empty,
        EpisodeStatus,
        HeadState,
        RenderReply,
        RenderRequest,
    )
    from egoseek.runtime import Node
    from egoseek.sim.camera_sim import CameraSim

    node = Node("camera")
    p = node.params(Params)
    try:
        sim = CameraSim(
            scene=p.scene_path or p.scene_seed,
            target=p.target,
            placement=p.placement,
            image_size=p.image_size,
            max_steps=p.max_steps,
            success_distance=p.success_distance,
            seed=p.seed,
            body_radius=p.body_radius,
        )
    except (ValueError, TypeError, FileNotFoundError, ImportError) as exc:
        node.log.error("cannot set up the scene: %s", exc)
        node.close()
        raise SystemExit(2) from None
    depth_pub = node.publisher("camera/depth", DepthImage)
    status_pub = node.publisher("episode/status", EpisodeStatus)

    def start_pose() -> BodyPose:
        x, y, yaw, height = (float(v) for v in sim.start[:4])
        return BodyPose(node.now(), x, y, yaw, height, episode=sim.episode, step=0)

    def publish_frame() -> None:
        frame = sim.render()
        stamp = node.now()
        tilt, pan = float(frame.state[4]), float(frame.state[5])
        depth_pub.publish(
            DepthImage(
                stamp=stamp, depth=frame.depth, mask=frame.mask, camera_pose=frame.camera_pose,
                pan=pan, tilt=tilt, episode=sim.episode, step=sim.steps,
            )
        )  # fmt: skip
        status_pub.publish(EpisodeStatus(stamp=stamp, **sim.status()))

    def on_body(msg: BodyPose) -> None:
        try:
            current = sim.set_body(msg.x, msg.y, msg.yaw, msg.height, msg.step, msg.episode)
        except ValueError as exc:
            node.log.warning("dropped body/pose: %s", exc)
            return
        if current and p.publish_on_pose:
            publish_frame()

    def on_head(msg: HeadState) -> None:
        try:
            sim.set_head(msg.tilt, msg.pan)
        except ValueError as exc:
            node.log.warning("dropped head/state: %s", exc)

    def on_render(req: RenderRequest) -> RenderReply:
        frame = sim.render_state([req.x, req.y, req.yaw, req.height, req.tilt, req.pan])
        return RenderReply(depth=frame.depth, mask=frame.mask, camera_pose=frame.camera_pose)

    def on_reset(_: Empty) -> BodyPose:
        sim.start_episode()
        node.log.info("episode %d: target at %s, start %s", sim.episode, sim.env.target, sim.start)
        publish_frame()
        return start_pose()

    node.subscribe("body/pose", BodyPose, on_body)
    node.subscribe("head/state", HeadState, on_head)
    node.service("camera/render", RenderRequest, RenderReply, on_render)
    node.service("episode/reset", Empty, BodyPose, on_reset)
    node.service("episode/start", Empty, BodyPose, lambda _: start_pose())
    if p.rate > 0:
        node.timer(p.rate, publish_frame)
    node.log.info(
        "camera ready: %s, target %s at %s, %dx%d, %g Hz",
        sim.env.scene.name, sim.env.target_name, sim.env.target.round(3), p.image_size,
        p.image_size, p.rate,
    )  # fmt: skip
    node.spin()


if __name__ == "__main__":
    main()
