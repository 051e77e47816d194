"""Policy node: the search policy in the graph (learning/serving.py does the work).

Serves ``policy/act`` (ActRequest -> ActReply). With ``stream`` on, it also turns each
``camera/depth`` frame (DepthImage), with the latest ``head/state`` (HeadState) and the
body's odometry (the latest ``body/pose``, BodyPose; none: a body that does not move), into a
``policy/action`` (Action), keeping the depth history itself: it acts on every frame (a deep queue, its drops counted in
``egoseek node list --json``), not only the newest. Deterministic (the mean action)
unless ``deterministic`` is false. A bad message is logged and dropped.
"""

from dataclasses import dataclass

from egoseek.runtime.node_params import param


@dataclass(frozen=True)
class Params:
    """Which policy serves, how, and on how many threads."""

    policy: str = param(
        "search",
        "search (the shipped policy; default: the same) | a path to a policy.pt | planner-clone | "
        "random | noisy (or another load_policy name)",
    )
    deterministic: bool = param(True, "evaluation mode: the same observation gives the same action")
    stream: bool = param(True, "also turn camera/depth + head/state into policy/action")
    history: int = param(5, "depth frames per observation", "[1, inf)")
    device: str = param("cpu", "torch device: cpu | cuda")
    seed: int = param(0, "seed of the random and noisy baselines")
    camera_height: float = param(
        1.65, "streaming without body/pose (a fixed rig): the camera's height (m)", "(0, 3)"
    )
    threads: int = param(
        1,
        "torch CPU threads (0: torch's default); 1 leaves the other cores to the graph",
        "[0, inf)",
    )


def main() -> None:
    from egoseek.learning.policy import PolicyError, load_policy
    from egoseek.learning.serving import PolicyServer
    from egoseek.messages import Action, ActReply, ActRequest, BodyPose, DepthImage, HeadState
    from egoseek.runtime import Node
    from egoseek.runtime.queues import EVERY_MESSAGE

    node = Node("policy")
    p = node.params(Params)
    if p.threads > 0:  # torch's default takes every core and fights the camera and replanner
        import torch

        torch.set_num_threads(p.threads)
    try:
        policy = load_policy(p.policy, device=p.device, seed=p.seed)
        server = PolicyServer(policy, history=p.history, deterministic=p.deterministic,
                              camera_height=p.camera_height)  # fmt: skip
    except (PolicyError, ValueError) as exc:
        node.log.error("%s", exc)
        node.close()
        raise SystemExit(2) from None
    node.service("policy/act", ActRequest, ActReply, server.act_request)
    if p.stream:
        actions = node.publisher("policy/action", Action)

        def on_depth(msg: DepthImage) -> None:
            try:
                for action in server.on_depth(msg):
                    actions.publish(action)
            except ValueError as exc:
                node.log.warning("dropped a camera/depth frame: %s", exc)

        # every frame and every pose, not the newest: each frame is paired with its pose and
        # goes into the policy's map and history (a dropped one changes what it does next)
        node.subscribe("camera/depth", DepthImage, on_depth, queue=EVERY_MESSAGE)
        node.subscribe("head/state", HeadState, server.on_head)

        def on_body(msg: BodyPose) -> None:
            try:
                for action in server.on_body(msg):  # a frame that waited for this pose
                    actions.publish(action)
            except ValueError as exc:
                node.log.warning("dropped a body/pose: %s", exc)

        node.subscribe("body/pose", BodyPose, on_body, queue=EVERY_MESSAGE)
    node.log.info("policy ready: %s (%s)", p.policy, "streaming" if p.stream else "service")
    node.spin()


if __name__ == "__main__":
    main()
