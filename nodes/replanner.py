"""Replanner node: online replanning (the paper's Algorithm 1) in the graph.

Uses ``episode/reset`` (camera node) to start episodes, ``camera/render`` for imagined and
regenerated observations, ``policy/act`` for the policy and ``motion/generate`` for the
character; the abstract model's transition runs here, on the same scene as the camera's.
Publishes ``plan`` (Plan: rows 1..execute_steps are the executed states) and ``head/command``
(HeadCommand) at ``rate`` steps/s; subscribes ``episode/status`` to end episodes. After
``episodes`` episodes (0 = forever) the node exits. Before the first episode it calls each
service in ``wait_for`` (Empty -> Empty; launch/sim.yaml: the viewer's ``viewer/ready``) and
waits up to ``wait_timeout`` s for an answer. Logic: :mod:`egoseek.motion.graph`.
"""

from dataclasses import dataclass

from egoseek.runtime.node_params import param


@dataclass(frozen=True)
class Params:
    """Algorithm 1's settings, the scene its abstract model moves in, and the run's pacing."""

    character: str = param("biped", "the motion node's character: fetch | biped | pfnn")
    scene_seed: int = param(0, "the camera node's home seed (the abstract model's collisions)")
    scene_path: str = param("", "or the camera node's mesh file")
    T: int = param(10, "plan horizon (steps)", "[1, inf)")
    M: int = param(3, "executed steps per plan", "[1, inf)")
    method: str = param("ours", "ours (Algorithm 1) | 1-step (the baseline)")
    one_step_horizon: int = param(5, "1-step: extrapolated steps", "[1, inf)")
    sidesteps: str = param(
        "auto", "plans may step sideways: auto (unless the character cannot) | yes | no"
    )
    stuck_cycles: int = param(
        3, "still cycles before the policy hears it is blocked (0: never)", "[0, inf)"
    )
    episodes: int = param(0, "stop after this many episodes (0: run forever)", "[0, inf)")
    rate: float = param(10.0, "executed steps per second (0: as fast as possible)", "[0, inf)")
    max_steps: int = param(100, "safety stop per episode (steps)", "[1, inf)")
    timeout: float = param(5.0, "service call timeout (s)", "(0, inf)")
    wait_for: str = param(
        "", "services to wait for before the first episode, comma-separated (viewer/ready)"
    )
    wait_timeout: float = param(
        30.0, "seconds to wait for each; then a warning, and the run starts anyway", "[0, inf)"
    )


def main() -> None:
    from egoseek.messages import Empty, EpisodeStatus, HeadCommand, Plan
    from egoseek.motion.graph import ReplannerLoop, build_replanner
    from egoseek.motion.replanner import ReplannerConfig
    from egoseek.runtime import Node, ServiceError

    node = Node("replanner")
    p = node.params(Params)
    try:
        config = ReplannerConfig(T=p.T, M=p.M, method=p.method, stuck_cycles=p.stuck_cycles,
                                 one_step_horizon=p.one_step_horizon)  # fmt: skip
        scene = p.scene_path or p.scene_seed
        replanner, reset_episode = build_replanner(
            node, p.character, scene, config, p.sidesteps, p.timeout
        )
    except (ValueError, FileNotFoundError) as exc:
        node.log.error("%s", exc)
        node.close()
        raise SystemExit(2) from None
    for name in [n.strip() for n in p.wait_for.split(",") if n.strip()]:
        node.log.info("waiting for %s", name)
        try:  # e.g. the viewer, whose video should show the first episode too
            node.client(name, Empty, Empty).call(Empty(), timeout=p.wait_timeout)
        except ServiceError as exc:
            node.log.warning("%s; starting without it", exc)
    plan_pub = node.publisher("plan", Plan)
    head_pub = node.publisher("head/command", HeadCommand)
    loop = ReplannerLoop(
        replanner, reset_episode, plan_pub.publish, head_pub.publish, node.shutdown,
        p.episodes, p.rate, p.max_steps, log=node.log,
    )  # fmt: skip

    def tick() -> None:
        try:
            loop.tick()
        except (ServiceError, ValueError) as exc:  # a node is missing, slow or replied badly
            node.log.warning("%s; trying again", exc)

    node.subscribe("episode/status", EpisodeStatus, loop.on_status)
    node.timer(200.0, tick)
    node.log.info("replanner ready: %s, T=%d M=%d, %s", p.character, p.T, p.M, p.method)
    node.spin()


if __name__ == "__main__":
    main()
