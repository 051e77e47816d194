"""A small, real log for the Foxglove tests: the camera node's library (CameraSim: the home of
seed 0, the Embree renderer, the YCB target) and the procedural biped make the messages a run
records, written with egoseek's LogWriter; plus a topic of a type no build knows."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from egoseek.logs import LogWriter
from egoseek.messages import (
    BodyPose,
    CharacterPose,
    DepthImage,
    EpisodeStatus,
    HeadCommand,
    Header,
    HeadState,
    Log,
    Plan,
    encode,
)

T0 = 1_800_000_000.0  # the log's first stamp (s)
STEPS = 6
UNKNOWN = "vendor/Widget"


def write_run_log(path: Path, topics: set[str] | None = None) -> dict:
    """Write the log (only ``topics``, when given); returns what went in, for comparisons."""
    from egoseek.motion import make_generator
    from egoseek.sim.camera_sim import CameraSim

    sim = CameraSim(scene=0, max_steps=100)
    sim.start_episode()
    gen = make_generator("biped")
    start = sim.start.copy()
    gen.reset(start)
    plan = start + np.outer(np.arange(11), [0.08, 0.0, 0.05, 0.0, -0.02, 0.04])
    chunk = gen.generate(plan, STEPS)
    sent: dict[str, list] = {}
    with LogWriter(path) as log:
        seq = 0

        def write(topic: str, msg, t: float) -> None:
            nonlocal seq
            if topics is None or topic in topics:
                log.write_message(topic, msg, seq, t, int(t * 1e9) + 1000)
                sent.setdefault(topic, []).append(msg)
            seq += 1

        write("rosout", Log(T0, 20, "camera ready: home-0", "camera", "camera", __file__, 7), T0)
        for i in range(STEPS):
            t = T0 + 0.1 * (i + 1)
            state = plan[i + 1]
            for k in range(3):  # the head's 50 Hz between two steps
                pan, tilt = float(state[5]) * (k + 1) / 3, float(state[4]) * (k + 1) / 3
                write("head/state", HeadState(t + 0.02 * k, pan, tilt, 0.1, -0.05), t + 0.02 * k)
            x, y, yaw, height = (float(v) for v in chunk.roots[i])
            sim.set_body(x, y, yaw, height, i + 1, sim.episode)
            sim.set_head(float(state[4]), float(state[5]))
            write("body/pose", BodyPose(t, x, y, yaw, height, sim.episode, i + 1), t)
            write("character/pose", CharacterPose(
                t, "biped", chunk.joints[i].astype(np.float32), list(gen.joint_names),
                np.asarray(gen.parents, np.int32), np.array([x, y, yaw, height]),
                float(state[5]), float(state[4]), episode=sim.episode, step=i + 1,
            ), t + 0.001)  # fmt: skip
            frame = sim.render()
            write("camera/depth", DepthImage(
                t, frame.depth, frame.mask, frame.camera_pose, float(frame.state[5]),
                float(frame.state[4]), sim.episode, i + 1,
            ), t + 0.002)  # fmt: skip
            write("episode/status", EpisodeStatus(stamp=t, **sim.status()), t + 0.003)
            write("head/command", HeadCommand(t, float(state[5]), float(state[4])), t + 0.004)
            if i % 3 == 0:
                actions = np.zeros((10, 5), np.float32)
                write("plan", Plan(t, plan.copy(), actions, i, 3, sim.episode, i), t + 0.005)
        if topics is None or UNKNOWN in topics:
            body, arrays = encode(Log(T0, 20, "not really a Log"))
            for i in range(2):
                header = Header(UNKNOWN, "0123456789abcdef", i, T0 + 0.2 * i, "vendor")
                log.write("vendor/widget", header, body, arrays, int((T0 + 0.2 * i) * 1e9))
            sent["vendor/widget"] = [body, body]
    return {"sent": sent, "scene": sim.env.scene, "plan": plan}
