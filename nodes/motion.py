"""Motion node: the motion generator (fetch, biped or pfnn) of the character.

Serves ``motion/generate`` (GenerateRequest -> GenerateReply: follow a plan, return its first M
poses). Subscribes ``plan`` (Plan) and plays its executed rows out as ``body/pose`` (BodyPose)
and ``character/pose`` (CharacterPose), one pose per tick at ``rate`` Hz. The logic is in
:class:`egoseek.motion.graph.MotionServer`; a bad request or plan is logged and refused.

A character that keeps its own footprint out of furniture (pfnn: it strays from plans) loads
the camera's scene (``scene_seed`` / ``scene_path``) for its clearance, as the replanner does in
one process; the others follow plans exactly and never load it.
"""

from dataclasses import dataclass

from egoseek.runtime.node_params import param


@dataclass(frozen=True)
class Params:
    """Which motion generator runs, and how fast it plays its poses out."""

    character: str = param("biped", "the motion generator: fetch | biped | pfnn")
    pfnn_weights: str = param("", "folder of the PFNN weights (character pfnn); see docs/motion.md")
    rate: float = param(
        10.0, "poses per second played out, one per abstract step (0: at once)", "[0, inf)"
    )
    scene_seed: int = param(0, "the camera node's scene: pfnn keeps its footprint out of its furniture")
    scene_path: str = param("", "the camera node's mesh file, when it has one (pfnn's clearance)")


def main() -> None:
    from egoseek.messages import BodyPose, CharacterPose, GenerateReply, GenerateRequest, Plan
    from egoseek.motion import make_generator
    from egoseek.motion.graph import MotionServer, scene_clearance
    from egoseek.runtime import Node

    node = Node("motion")
    p = node.params(Params)
    try:
        generator = make_generator(p.character, pfnn_weights=p.pfnn_weights or None)
        if generator.uses_clearance:
            generator.keep_free(scene_clearance(p.scene_seed, p.scene_path))
        server = MotionServer(generator)
    except (ValueError, FileNotFoundError) as exc:  # a bad character, PFNN weights or scene
        node.log.error("%s", exc)
        node.close()
        raise SystemExit(2) from None
    body_pub = node.publisher("body/pose", BodyPose)
    character_pub = node.publisher("character/pose", CharacterPose)

    def publish_next() -> bool:
        poses = server.next_pose(node.now())
        if poses is not None:
            body_pub.publish(poses[0])
            character_pub.publish(poses[1])
        return poses is not None

    def on_plan(msg: Plan) -> None:
        try:
            server.on_plan(msg)
        except ValueError as exc:
            node.log.warning("dropped plan %d: %s", msg.plan_id, exc)
        while p.rate <= 0 and publish_next():  # no pacing: every pose at once
            pass

    node.service("motion/generate", GenerateRequest, GenerateReply, server.on_generate)
    node.subscribe("plan", Plan, on_plan)
    if p.rate > 0:
        node.timer(p.rate, publish_next)
    kept = " (footprint kept out of the scene's furniture)" if generator.uses_clearance else ""
    node.log.info("motion ready: %s at %g poses/s%s", p.character, p.rate, kept)
    node.spin()


if __name__ == "__main__":
    main()
