"""A picture of the shipped layout's views, drawn from an exported file's Foxglove channels only
(decoded with the foxglove-sdk's protobuf schemas): a stand-in for a screenshot of Foxglove,
which is not available here. The 3D view (pyvista, offscreen) shows ``/scene/*`` placed by
``/tf``; the images are ``/camera/depth`` (turbo, 0-5 m, as the layout's Image panel) and
``/camera/mask``; the plots are ``/episode/progress`` and ``/head/joints``; the log panel is
``/rosout``. Arranged as docs/foxglove/egoseek-layout.json arranges its panels::

    python -m egoseek.foxglove.preview run.foxglove.mcap -o layout.png [--at SECONDS]
"""

from __future__ import annotations

import argparse
import bisect
from pathlib import Path

import numpy as np

from .client import decoder, stamp

TOPICS = ("/tf", "/scene/home", "/scene/body", "/scene/character", "/scene/frustum",
          "/scene/plan", "/scene/target", "/camera/depth", "/camera/mask", "/episode/progress",
          "/head/joints", "/rosout")  # fmt: skip


def read_channels(path: str | Path) -> dict[str, list[tuple[float, object]]]:
    """``{topic: [(log time s, decoded message)]}`` of the Foxglove channels in ``path``."""
    from mcap.reader import make_reader

    out: dict[str, list] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(
            topics=list(TOPICS), log_time_order=True
        ):
            out.setdefault(channel.topic, []).append(
                (message.log_time * 1e-9, decoder(schema.name)(message.data))
            )
    return out


def _before(items: list, t: float):
    """The last item logged at or before ``t`` (None when there is none)."""
    i = bisect.bisect_right([when for when, _ in items], t)
    return items[i - 1][1] if i else None


def _matrix(tf) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    q, v = tf.rotation, tf.translation
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    m[:3, 3] = [v.x, v.y, v.z]
    return m


def frames_at(tfs: list, t: float) -> dict[str, np.ndarray]:
    """world_from_FRAME for every frame, from the last transform of each child before ``t``."""
    latest: dict[str, object] = {}
    for when, message in tfs:
        if when > t:
            break
        for tf in message.transforms:
            latest[tf.child_frame_id] = tf
    world = {"world": np.eye(4)}
    for _ in range(len(latest)):
        for child, tf in latest.items():
            if child not in world and tf.parent_frame_id in world:
                world[child] = world[tf.parent_frame_id] @ _matrix(tf)
    return world


def _color(c) -> tuple[float, float, float]:
    return (c.r, c.g, c.b)


def render_3d(channels: dict, t: float, size=(900, 760)) -> np.ndarray:
    """The 3D panel: the scene entities at time ``t``, seen from above and behind the body."""
    import pyvista as pv

    frames = frames_at(channels.get("/tf", []), t)
    theme = pv.themes.DocumentTheme()
    theme.multi_samples = 0
    plotter = pv.Plotter(off_screen=True, window_size=size, theme=theme)
    plotter.set_background("#15171c")
    for topic in ("/scene/home", "/scene/body", "/scene/character", "/scene/frustum",
                  "/scene/plan", "/scene/target"):  # fmt: skip
        update = _before(channels.get(topic, []), t)
        for entity in [] if update is None else update.entities:
            pose = frames.get(entity.frame_id)
            if pose is not None:
                _draw_entity(plotter, pv, entity, pose)
    body = frames.get("body", np.eye(4))
    focus = body[:3, 3]
    heading = body[:3, 0]
    plotter.camera.focal_point = focus
    plotter.camera.position = focus - 6.0 * heading + np.array([0.0, 0.0, 8.0])
    plotter.camera.up = (0, 0, 1)
    image = plotter.screenshot(return_img=True)
    plotter.close()
    return image


def _draw_entity(plotter, pv, entity, pose: np.ndarray) -> None:
    def world(points: np.ndarray) -> np.ndarray:
        return points @ pose[:3, :3].T + pose[:3, 3]

    for tri in entity.triangles:
        points = world(np.array([[p.x, p.y, p.z] for p in tri.points]))
        faces = np.column_stack(
            [np.full(len(points) // 3, 3), np.arange(len(points)).reshape(-1, 3)]
        )
        mesh = pv.PolyData(points, faces.ravel())
        rgb = np.array([_color(c) for c in tri.colors]) if tri.colors else None
        if rgb is not None:
            mesh.point_data["rgb"] = (rgb * 255).astype(np.uint8)
            plotter.add_mesh(mesh, scalars="rgb", rgb=True, lighting=False)
        else:
            plotter.add_mesh(mesh, color=_color(tri.color), lighting=False)
    for line in entity.lines:
        points = world(np.array([[p.x, p.y, p.z] for p in line.points]))
        if len(points) < 2:
            continue
        if line.type == 2:  # a list of segments, by index pairs when given
            idx = np.array(line.indices) if line.indices else np.arange(len(points))
            cells = np.column_stack([np.full(len(idx) // 2, 2), idx.reshape(-1, 2)]).ravel()
            poly = pv.PolyData(points, lines=cells)
        else:
            poly = pv.lines_from_points(points)
        plotter.add_mesh(poly, color=_color(line.color), line_width=max(2, 60 * line.thickness))
    for cyl in entity.cylinders:
        centre = world(np.array([[cyl.pose.position.x, cyl.pose.position.y, cyl.pose.position.z]]))[
            0
        ]
        shape = pv.Cylinder(
            center=centre, direction=pose[:3, 2], radius=cyl.size.x / 2, height=cyl.size.z
        )
        plotter.add_mesh(shape, color=_color(cyl.color), opacity=max(cyl.color.a, 0.3))
    for ball in entity.spheres:
        centre = world(
            np.array([[ball.pose.position.x, ball.pose.position.y, ball.pose.position.z]])
        )[0]
        plotter.add_mesh(pv.Sphere(radius=ball.size.x / 2, center=centre), color=_color(ball.color))
    for text in entity.texts:
        at = world(np.array([[text.pose.position.x, text.pose.position.y, text.pose.position.z]]))
        plotter.add_point_labels(at, [text.text], font_size=14, text_color=_color(text.color),
                                 shape_opacity=0.0, show_points=False)  # fmt: skip


def render_layout(path: str | Path, out: str | Path, at: float | None = None) -> Path:
    """Draw the layout's panels at ``at`` s into the log (default: its last camera frame)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    channels = read_channels(path)
    depths = channels.get("/camera/depth", [])
    start = min(items[0][0] for items in channels.values() if items)
    t = depths[-1][0] if at is None and depths else start + (at or 0.0)
    fig = plt.figure(figsize=(16, 8.4), dpi=100, facecolor="#1d1f23")
    grid = fig.add_gridspec(5, 4, width_ratios=[1.2, 1.2, 1, 1], left=0.01, right=0.99,
                            top=0.91, bottom=0.05, wspace=0.12, hspace=0.6)  # fmt: skip
    ax3d = fig.add_subplot(grid[:, :2])
    ax3d.imshow(render_3d(channels, t))
    ax3d.set_axis_off()
    _title(ax3d, "3D: /scene/* placed by /tf (world -> body -> head -> camera)")
    for col, (topic, cmap, vmax) in enumerate((("/camera/depth", "turbo", 5.0),
                                               ("/camera/mask", "gray", 255))):  # fmt: skip
        ax = fig.add_subplot(grid[:2, 2 + col])
        image = _before(channels.get(topic, []), t)
        if image is not None:
            dtype = "<f4" if image.encoding == "32FC1" else np.uint8
            pixels = np.frombuffer(image.data, dtype).reshape(image.height, image.width)
            ax.imshow(pixels, cmap=cmap, vmin=0, vmax=vmax)
        _title(ax, f"{topic} ({image.encoding if image else 'none'})")
    for col, (topic, rows, title) in enumerate((
        ("/episode/progress", (0, 1), "distance to target (m), success"),
        ("/head/joints", (0, 1), "head pan, tilt (rad)"),
    )):  # fmt: skip
        ax = fig.add_subplot(grid[2:4, 2 + col])
        items = [(when - start, m) for when, m in channels.get(topic, []) if when <= t]
        for row in rows:
            if items:
                ax.plot([w for w, _ in items], [m.joints[row].position for _, m in items],
                        label=items[0][1].joints[row].name)  # fmt: skip
        ax.legend(loc="upper right", fontsize=8)
        ax.set_xlabel("s", color="w")
        ax.tick_params(colors="w", labelsize=8)
        _title(ax, f"{topic}: {title}")
    ax = fig.add_subplot(grid[4, 2:])
    logs = [m for when, m in channels.get("/rosout", []) if when <= t][-6:]
    levels = {1: "DEBUG", 2: "INFO", 3: "WARN", 4: "ERROR", 5: "FATAL"}
    text = "\n".join(f"{stamp(m.timestamp) - start:7.2f}  {levels.get(m.level, '?'):5} "
                     f"[{m.name}] {m.message[:90]}" for m in logs)  # fmt: skip
    ax.text(0.0, 1.0, text, va="top", ha="left", family="monospace", fontsize=8, color="w")
    ax.set_axis_off()
    _title(ax, "/rosout (foxglove.Log)")
    fig.suptitle(f"{Path(path).name} at {t - start:.1f} s: the egoseek layout's panels",
                 color="w", fontsize=12)  # fmt: skip
    out = Path(out)
    fig.savefig(out, facecolor=fig.get_facecolor())
    plt.close(fig)
    return out


def _title(ax, text: str) -> None:
    ax.set_title(text, color="w", fontsize=9, loc="left")
    if not ax.axison:
        return
    ax.set_facecolor("#24272e")
    for spine in ax.spines.values():
        spine.set_color("#555")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m egoseek.foxglove.preview", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    parser.add_argument("file", help="an exported file (egoseek log export --foxglove)")
    parser.add_argument("-o", "--output", default="foxglove-layout.png")
    parser.add_argument("--at", type=float, default=None, help="seconds into the log")
    args = parser.parse_args(argv)
    print(render_layout(args.file, args.output, args.at))


if __name__ == "__main__":
    main()
