"""Pictures and video of a search run, offscreen: one library for the viewer node and the demo.

- :class:`FrameRenderer` keeps a pyvista plotter between frames: the home, cut away at
  ``ViewConfig.cutaway`` so the rooms show from above, the character's skeleton, its plan, its
  gaze (the camera frustum), the target and the path so far. :meth:`FrameRenderer.render` gives
  one frame: the third-person view with the first-person depth (target mask in red) beside it.
- :func:`render_frame` is the same for a single picture, arrays in, picture out.
- :class:`~egoseek.viewer.video.VideoWriter` and :func:`~egoseek.viewer.video.write_video`
  (in ``video``) write frames to an mp4 (imageio-ffmpeg).

:mod:`egoseek.viewer.run_view` builds on it: the pipeline's messages (live, or read from a log)
into frames, and the summary picture (``write_summary``, ``render_log``).

pyvista renders offscreen through EGL on Mesa's llvmpipe here, with no X server (docs/architecture.md, Layers: the viewer).
Only colour is read back; multisampling is off anyway, for speed (see FrameRenderer).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

COLOURS = {
    "floor": "#d8c9ab",
    "wall": "#f2efe9",
    "furniture": "#b99a7b",
    "cut": "#5b5249",  # the inside of cut-away walls and furniture, seen from above
    "skeleton": "#1971c2",
    "head": "#f0c8a0",
    "plan": "#2f9e44",
    "executed": "#0b6b2a",
    "trail": "#4a6fa5",
    "gaze": "#f59f00",
    "target": "#e03131",
    "background": "#ffffff",
}


CAPTION = 24  # pixels at the top of a frame kept for its caption line


@dataclass(frozen=True)
class ViewConfig:
    """How the third-person view looks. At the defaults a frame takes about 70 ms on llvmpipe
    here (docs/bench/viewer.md)."""

    width: int = 640
    """Third-person view width (pixels); the depth panel adds ``height`` more."""
    height: int = 360
    """Frame height (pixels)."""
    distance: float = 7.0
    """Camera distance from the character (m)."""
    elevation_deg: float = 60.0
    """Camera elevation above the horizontal."""
    azimuth_deg: float = -70.0
    """World direction the camera looks *from* (0 = from +X, -90 = from -Y). Fixed, so the
    picture does not swing round when the character turns."""
    cutaway: float = 1.2
    """Walls and furniture are cut at this height (m) so the rooms show; 0 keeps them whole."""
    frustum_range: float = 0.7
    """Length of the drawn gaze frustum (m)."""
    depth_panel: bool = True
    """Put the first-person depth beside the third-person view."""
    minimap_width: int = 190
    """Width of the home's top view in the view's corner (pixels); 0 = none."""


class Skeleton(NamedTuple):
    """A full-body pose: world joint positions ``joints[J, 3]`` and ``parents[J]`` (-1 = root).
    An ``egoseek/CharacterPose`` message works wherever a Skeleton does."""

    joints: np.ndarray
    parents: np.ndarray
    joint_names: tuple[str, ...] = ()


# ------------------------------------------------------------------------------ the home


def scene_parts(mesh, cutaway: float) -> dict[str, Any]:
    """The scene mesh (trimesh) as pyvista meshes by kind: ``floor``, ``wall``, ``furniture``.

    Connected parts that reach 2.4 m are walls, parts no higher than 1 cm are floor, the rest
    furniture (a mesh file that is one part is all furniture). Each is clipped at ``cutaway``.
    """
    import pyvista as pv

    groups: dict[str, list] = {"floor": [], "wall": [], "furniture": []}
    for part in mesh.split(only_watertight=False) or [mesh]:
        zmin, zmax = part.bounds[:, 2]
        kind = "floor" if zmax <= 0.01 else "wall" if zmax >= 2.4 and zmin < 0.1 else "furniture"
        groups[kind].append(part)
    out = {}
    for kind, parts in groups.items():
        if not parts:
            continue
        vertices = np.concatenate([p.vertices for p in parts])
        offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
        faces = np.concatenate([p.faces + o for p, o in zip(parts, offsets, strict=True)])
        poly = pv.PolyData(vertices, np.column_stack([np.full(len(faces), 3), faces]).ravel())
        if cutaway > 0 and kind != "floor":
            poly = poly.clip(normal="z", origin=(0.0, 0.0, cutaway), invert=True)
        if poly.n_points:
            out[kind] = poly
    return out


def depth_panel(depth: np.ndarray | None, mask: np.ndarray | None, size: int) -> np.ndarray:
    """First-person depth as an RGB picture ``[size, size, 3]``: near is bright, far dark,
    nothing (depth 1) black; target pixels red. Scaled up by whole pixels (no blur) and put at
    the bottom, leaving a band of ``CAPTION`` pixels at the top for a caption."""
    panel = np.full((size, size, 3), 24, np.uint8)
    if depth is None:
        return panel
    d = np.clip(np.asarray(depth, np.float32), 0.0, 1.0)
    grey = (235.0 * (1.0 - d) ** 1.5 + 20.0 * (d < 1.0)).astype(np.uint8)
    rgb = np.repeat(grey[:, :, None], 3, axis=2)
    if mask is not None and np.any(mask):
        hit = np.asarray(mask) > 0
        rgb[hit] = (0.35 * rgb[hit] + 0.65 * np.array([230, 30, 30])).astype(np.uint8)
    room = size - CAPTION if size > 2 * CAPTION else size
    scale = max(1, room // max(rgb.shape[:2]))
    rgb = rgb.repeat(scale, axis=0).repeat(scale, axis=1)[:size, :size]
    top, left = size - rgb.shape[0] - (room - rgb.shape[0]) // 2, (size - rgb.shape[1]) // 2
    panel[top : top + rgb.shape[0], left : left + rgb.shape[1]] = rgb
    return panel


def frustum(camera_pose: np.ndarray, reach: float, fov_deg: float = 90.0) -> tuple:
    """The gaze pyramid of a ``world_from_camera`` pose: ``(points[5, 3], triangles[4, 3])``,
    apex first. The camera looks along its +X (docs/contracts.md)."""
    half = math.tan(math.radians(fov_deg) / 2.0)
    corners = np.array([[1, half, half], [1, -half, half], [1, -half, -half], [1, half, -half]])
    pose = np.asarray(camera_pose, np.float64)
    world = pose[:3, 3] + (reach * corners) @ pose[:3, :3].T
    points = np.vstack([pose[:3, 3], world])
    return points, np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]])


# ---------------------------------------------------------------------------- the frames


class FrameRenderer:
    """Renders frames of one home; keep one per run (building the plotter costs about a second).

    Args:
        scene: a :class:`egoseek.sim.Scene` (or anything with ``.mesh``), or a trimesh mesh.
        config: the view (:class:`ViewConfig`).
    """

    def __init__(self, scene, config: ViewConfig | None = None):
        import pyvista as pv
        from vtkmodules.vtkCommonCore import vtkObject

        vtkObject.GlobalWarningDisplayOff()  # "bad X server connection": it renders offscreen
        self.config = c = config or ViewConfig()
        mesh = getattr(scene, "mesh", scene)
        self.bounds = np.asarray(mesh.bounds, np.float64)
        theme = pv.themes.DocumentTheme()
        theme.multi_samples = 0  # VTK's default 8x multisampling triples the cost on llvmpipe
        self.plotter = pv.Plotter(
            off_screen=True, window_size=(c.width, c.height), lighting="none", theme=theme
        )
        # One light that moves with the camera, up and to the right of it: a light kit's five
        # lights cost twice as much on llvmpipe for little gain at this size.
        self.plotter.add_light(pv.Light(position=(0.4, 0.6, 1.0), light_type="camera light"))
        self.plotter.set_background(COLOURS["background"])
        for kind, poly in scene_parts(mesh, c.cutaway).items():
            actor = self.plotter.add_mesh(
                poly, color=COLOURS[kind], ambient=0.45, diffuse=0.6, smooth_shading=False
            )
            actor.backface_prop.color = COLOURS["cut"]
            actor.backface_prop.ambient, actor.backface_prop.diffuse = 1.0, 0.0
        self._dynamic: list = []
        self._font = _font(15)
        self.minimap = MiniMap.render(self.plotter, self.bounds, min(c.minimap_width, c.width // 2))

    def close(self) -> None:
        self.plotter.close()

    def render(
        self,
        pose=None,
        plan: np.ndarray | None = None,
        depth: np.ndarray | None = None,
        mask: np.ndarray | None = None,
        target: np.ndarray | None = None,
        camera_pose: np.ndarray | None = None,
        trail: np.ndarray | None = None,
        executed: int = 0,
        caption: str = "",
    ) -> np.ndarray:
        """One frame ``[height, width (+ height), 3]`` uint8. Everything is optional.

        Args:
            pose: a :class:`Skeleton` or a CharacterPose message (joints, parents).
            plan: abstract states ``[N, 6]`` (or ``[N, 2+]``: x, y first), drawn on the floor.
            depth, mask: the first-person frame (``[H, W]`` in [0, 1], and uint8).
            target: the target's position ``[3]``.
            camera_pose: ``world_from_camera`` ``[4, 4]`` for the gaze frustum.
            trail: the body's path so far ``[N, 2]``.
            executed: the plan's first rows (after row 0) that are executed, drawn darker.
            caption: one line written over the top of the frame.
        """
        for actor in self._dynamic:
            self.plotter.remove_actor(actor, render=False)
        self._dynamic = []
        self._add_trail(trail)
        self._add_plan(plan, executed)
        self._add_skeleton(pose)
        self._add_gaze(camera_pose)
        self._add_target(target)
        self._aim(pose, camera_pose)
        view = _snapshot(self.plotter).copy()
        if self.minimap is not None:
            body = _body_marker(pose, camera_pose)
            inset = self.minimap.draw(trail, body, target)
            h, w = inset.shape[:2]
            view[CAPTION + 2 : CAPTION + 2 + h, -w - 4 : -4] = inset[: view.shape[0] - CAPTION - 2]
        if self.config.depth_panel:
            view = np.concatenate([view, depth_panel(depth, mask, self.config.height)], axis=1)
        return self._caption(view, caption, depth is not None)

    # -- the dynamic actors ----------------------------------------------------------------

    def _add(self, mesh, **style) -> None:
        self._dynamic.append(self.plotter.add_mesh(mesh, reset_camera=False, render=False, **style))

    def _add_trail(self, trail) -> None:
        if trail is not None and len(trail) >= 2:
            self._add(_polyline(np.asarray(trail)[:, :2], 0.015), color=COLOURS["trail"],
                      line_width=3, render_lines_as_tubes=True)  # fmt: skip

    def _add_plan(self, plan, executed: int) -> None:
        if plan is None or len(plan) < 2:
            return
        xy = np.asarray(plan, np.float64)[:, :2]
        self._add(_polyline(xy, 0.03), color=COLOURS["plan"], line_width=4,
                  render_lines_as_tubes=True)  # fmt: skip
        self._add(_points(xy, 0.03), color=COLOURS["plan"], point_size=9,
                  render_points_as_spheres=True)  # fmt: skip
        if executed > 0:
            done = xy[: executed + 1]
            self._add(_polyline(done, 0.035), color=COLOURS["executed"], line_width=7,
                      render_lines_as_tubes=True)  # fmt: skip

    def _add_skeleton(self, pose) -> None:
        if pose is None:
            return
        import pyvista as pv

        joints = np.asarray(pose.joints, np.float64)
        parents = np.asarray(pose.parents, np.int64)
        bones = [(i, int(p)) for i, p in enumerate(parents) if 0 <= p < len(joints)]
        if bones:
            lines = np.array([[2, a, b] for a, b in bones]).ravel()
            self._add(pv.PolyData(joints, lines=lines), color=COLOURS["skeleton"], line_width=7,
                      render_lines_as_tubes=True)  # fmt: skip
        self._add(pv.PolyData(joints), color=COLOURS["skeleton"], point_size=10,
                  render_points_as_spheres=True)  # fmt: skip
        names = [str(n).lower() for n in getattr(pose, "joint_names", ())]
        if "head" in names:
            centre = joints[names.index("head")] + (0.0, 0.0, 0.06)
            self._add(
                pv.Sphere(radius=0.11, center=centre), color=COLOURS["head"], smooth_shading=True
            )

    def _add_gaze(self, camera_pose) -> None:
        if camera_pose is None:
            return
        import pyvista as pv

        points, triangles = frustum(camera_pose, self.config.frustum_range)
        faces = np.column_stack([np.full(len(triangles), 3), triangles]).ravel()
        self._add(pv.PolyData(points, faces), color=COLOURS["gaze"], opacity=0.15)
        edges = np.array([2, 0, 1, 2, 0, 2, 2, 0, 3, 2, 0, 4, 5, 1, 2, 3, 4, 1])
        self._add(pv.PolyData(points, lines=edges), color=COLOURS["gaze"], line_width=2)

    def _add_target(self, target) -> None:
        if target is None:
            return
        import pyvista as pv

        base = np.asarray(target, np.float64)[:3]
        self._add(pv.Sphere(radius=0.09, center=base + (0, 0, 0.1)), color=COLOURS["target"],
                  smooth_shading=True)  # fmt: skip
        pin = pv.Line(base + (0, 0, 0.2), (base[0], base[1], max(base[2] + 0.8, 1.8)))
        self._add(pin, color=COLOURS["target"], line_width=3)

    def _aim(self, pose, camera_pose) -> None:
        """Look at the character from the fixed direction; the whole home when there is none."""
        c = self.config
        if pose is not None:
            focal = np.asarray(pose.joints, np.float64)[:, :2].mean(axis=0)
            focal, distance = np.r_[focal, 0.6], c.distance
        elif camera_pose is not None:
            focal, distance = np.r_[np.asarray(camera_pose)[:2, 3], 0.6], c.distance
        else:
            lo, hi = self.bounds
            focal = np.r_[(lo[:2] + hi[:2]) / 2.0, 0.0]
            distance = 1.1 * float(np.linalg.norm(hi[:2] - lo[:2]))
        e, a = math.radians(c.elevation_deg), math.radians(c.azimuth_deg)
        offset = distance * np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a),
                                      math.sin(e)])  # fmt: skip
        camera = self.plotter.camera
        camera.focal_point, camera.position, camera.up = focal, focal + offset, (0, 0, 1)
        camera.view_angle = 40.0
        camera.clipping_range = (0.1, 4 * distance)

    def _caption(self, frame: np.ndarray, caption: str, has_depth: bool) -> np.ndarray:
        from PIL import Image, ImageDraw

        image = Image.fromarray(frame)
        draw = ImageDraw.Draw(image)
        if caption:
            draw.rectangle((0, 0, self.config.width, CAPTION - 2), fill=(255, 255, 255))
            draw.text((8, 3), caption, fill=(30, 30, 30), font=self._font)
        if self.config.depth_panel:
            label = "first person: depth, target red" if has_depth else "no first-person frame yet"
            draw.text((self.config.width + 8, 3), label, fill=(230, 230, 230), font=self._font)
        return np.asarray(image)


class MiniMap:
    """The home seen from straight above, rendered once; markers are drawn on it per frame.

    ``image`` is ``[h, w, 3]``; :meth:`pixels` maps world xy to its (column, row) pixels.
    """

    def __init__(self, image: np.ndarray, origin: np.ndarray, metres_per_pixel: float):
        self.image, self.origin, self.metres_per_pixel = image, origin, metres_per_pixel

    @classmethod
    def render(cls, plotter, bounds: np.ndarray, width: int) -> MiniMap | None:
        """A top view of ``bounds`` (the scene's) ``width`` pixels wide, with ``plotter``'s
        static actors; None when ``width`` is 0."""
        if width <= 0:
            return None
        from PIL import Image

        (x0, y0), (x1, y1) = bounds[0, :2], bounds[1, :2]
        w_px, h_px = plotter.window_size
        half_height = 0.5 * max(y1 - y0, (x1 - x0) * h_px / w_px) * 1.02
        camera = plotter.camera
        camera.parallel_projection, camera.parallel_scale = True, half_height
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        camera.focal_point, camera.position, camera.up = (*centre, 0.0), (*centre, 30.0), (0, 1, 0)
        camera.clipping_range = (1.0, 60.0)
        shot = _snapshot(plotter)
        camera.parallel_projection = False
        scale = 2 * half_height / h_px  # metres per screenshot pixel
        col0 = int(w_px / 2 + (x0 - centre[0]) / scale)
        col1 = int(math.ceil(w_px / 2 + (x1 - centre[0]) / scale))
        row0 = int(h_px / 2 - (y1 - centre[1]) / scale)
        row1 = int(math.ceil(h_px / 2 - (y0 - centre[1]) / scale))
        crop = shot[max(row0, 0) : row1, max(col0, 0) : col1]
        height = max(1, round(crop.shape[0] * width / crop.shape[1]))
        image = np.asarray(Image.fromarray(crop).resize((width, height), Image.LANCZOS))
        metres_per_pixel = (x1 - x0) / width
        return cls(image, np.array([x0, y1]), metres_per_pixel)

    def pixels(self, xy: np.ndarray) -> np.ndarray:
        """World ``xy[..., 2]`` -> minimap ``(column, row)`` pixels (row 0 at the top)."""
        xy = np.asarray(xy, np.float64)
        return np.stack([(xy[..., 0] - self.origin[0]), (self.origin[1] - xy[..., 1])], -1) / (
            self.metres_per_pixel
        )

    def draw(self, trail=None, body=None, target=None) -> np.ndarray:
        """The map with the path so far, the body (``[x, y, heading]``) and the target."""
        from PIL import Image, ImageDraw

        image = Image.fromarray(self.image)
        draw = ImageDraw.Draw(image)
        if trail is not None and len(trail) >= 2:
            draw.line([tuple(p) for p in self.pixels(np.asarray(trail)[:, :2])],
                      fill=_rgb(COLOURS["trail"]), width=2)  # fmt: skip
        if target is not None:
            cx, cy = self.pixels(np.asarray(target)[:2])
            draw.ellipse((cx - 5, cy - 5, cx + 5, cy + 5), fill=_rgb(COLOURS["target"]),
                         outline=(255, 255, 255))  # fmt: skip
        if body is not None:
            x, y, heading = body
            cx, cy = self.pixels(np.array([x, y]))
            hx, hy = self.pixels(
                np.array([x + 0.8 * math.cos(heading), y + 0.8 * math.sin(heading)])
            )
            draw.line([(cx, cy), (hx, hy)], fill=_rgb(COLOURS["gaze"]), width=3)
            draw.ellipse((cx - 4, cy - 4, cx + 4, cy + 4), fill=_rgb(COLOURS["skeleton"]))
        draw.rectangle((0, 0, image.width - 1, image.height - 1), outline=(90, 90, 90))
        return np.asarray(image)


def _body_marker(pose, camera_pose) -> tuple[float, float, float] | None:
    """``(x, y, gaze heading)`` for the minimap: from the camera pose, else the pose's root."""
    if camera_pose is not None:
        m = np.asarray(camera_pose, np.float64)
        return float(m[0, 3]), float(m[1, 3]), math.atan2(m[1, 0], m[0, 0])
    if pose is not None:
        root = getattr(pose, "root", None)
        if root is not None and len(root) >= 3:
            return float(root[0]), float(root[1]), float(root[2])
        centre = np.asarray(pose.joints, np.float64)[:, :2].mean(axis=0)
        return float(centre[0]), float(centre[1]), 0.0
    return None


def render_frame(
    scene,
    pose=None,
    plan: np.ndarray | None = None,
    depth: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    target: np.ndarray | None = None,
    camera_pose: np.ndarray | None = None,
    config: ViewConfig | None = None,
    **extra,
) -> np.ndarray:
    """One picture ``[H, W, 3]`` uint8 (see :meth:`FrameRenderer.render`). It builds a plotter
    each call; for many frames keep a :class:`FrameRenderer`."""
    renderer = FrameRenderer(scene, config)
    try:
        return renderer.render(pose, plan, depth, mask, target, camera_pose, **extra)
    finally:
        renderer.close()


def _polyline(xy: np.ndarray, z: float):
    import pyvista as pv

    return pv.lines_from_points(np.column_stack([xy, np.full(len(xy), z)]))


def _points(xy: np.ndarray, z: float):
    import pyvista as pv

    return pv.PolyData(np.column_stack([xy, np.full(len(xy), z)]))


def _snapshot(plotter) -> np.ndarray:
    """Render and read the picture back (pyvista's screenshot renders only the first time)."""
    plotter.render()
    return plotter.screenshot(return_img=True)[:, :, :3]


def _rgb(hex_colour: str) -> tuple[int, int, int]:
    return tuple(int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))


def _font(size: int):
    from PIL import ImageFont

    return ImageFont.load_default(size=size)
