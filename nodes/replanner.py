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

PARAMS = {
    "character": "biped",  # must match the motion node's
    "scene_seed": 0,  # the camera node's scene (for the abstract model's collisions)
    "scene_path": "",
    "T": 10,  # plan horizon (steps)
    "M": 3,  # executed steps per plan
    "method": "ours",  # ours | 1-step
    "one_step_horizon": 5,  # 1-step: extrapolated steps
    "sidesteps": "auto",  # plans may step sideways: auto (unless the character cannot) | yes | no
    "stuck_cycles": 3,  # still cycles before the policy hears it is blocked (0 = never)
    "episodes": 0,  # stop after this many episodes (0 = run forever)
    "rate": 10.0,  # executed steps per second (0 = as fast as possible)
    "max_steps": 100,  # safety stop per episode
    "timeout": 5.0,  # service call timeout (s)
    "wait_for": "",  # services to wait for before the first episode, comma-separated (viewer/ready)
    "wait_timeout": 30.0,  # seconds to wait for each; then a warning, and the run starts anyway
}
RANGES = {  # launch/ranges.py: checked by the launcher before anything starts
    "T": "[1, inf)",
    "M": "[1, inf)",
    "one_step_horizon": "[1, inf)",
    "stuck_cycles": "[0, inf)",
    "episodes": "[0, inf)",
    "rate": "[0, inf)",  # 0: as fast as possible
    "max_steps": "[1, inf)",
    "timeout": "(0, inf)",
    "wait_timeout": "[0, inf)",
}


def main() -> None:
    from egoseek.messages import Empty, EpisodeStatus, HeadCommand, Plan
    from egoseek.motion.graph import ReplannerLoop, build_replanner
    from egoseek.runtime import Node, ServiceError

    node = Node("replanner")
    p = {name: node.param(name, default) for name, default in PARAMS.items()}
    try:
        replanner, reset_episode = build_replanner(node, p)
    except (ValueError, FileNotFoundError) as exc:
        node.log.error("%s", exc)
        node.close()
        raise SystemExit(2) from None
    for name in [n.strip() for n in str(p["wait_for"]).split(",") if n.strip()]:
        node.log.info("waiting for %s", name)
        try:  # e.g. the viewer, whose video should show the first episode too
            node.client(name, Empty, Empty).call(Empty(), timeout=float(p["wait_timeout"]))
        except ServiceError as exc:
            node.log.warning("%s; starting without it", exc)
    plan_pub = node.publisher("plan", Plan)
    head_pub = node.publisher("head/command", HeadCommand)
    loop = ReplannerLoop(
        replanner, reset_episode, plan_pub.publish, head_pub.publish, node.shutdown,
        p["episodes"], p["rate"], p["max_steps"], log=node.log,
    )  # fmt: skip

    def tick() -> None:
        try:
            loop.tick()
        except (ServiceError, ValueError) as exc:  # a node is missing, slow or replied badly
            node.log.warning("%s; trying again", exc)

    node.subscribe("episode/status", EpisodeStatus, loop.on_status)
    node.timer(200.0, tick)
    node.log.info("replanner ready: %s, T=%d M=%d, %s", p["character"], p["T"], p["M"], p["method"])
    node.spin()


if __name__ == "__main__":
    main()
