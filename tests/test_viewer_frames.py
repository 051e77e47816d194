"""The viewer library on a real home: frames (pyvista offscreen), video, summary picture.

The character is the real biped generator's pose, the first-person frame the real renderer's,
looking at the real YCB target placed on the floor in front of it.
"""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from egoseek.motion import make_generator
from egoseek.sim import DepthCamera, camera_pose_from_state, load_target, make_home
from egoseek.viewer.frames import (
    CAPTION,
    COLOURS,
    FrameRenderer,
    MiniMap,
    Skeleton,
    ViewConfig,
    depth_panel,
    render_frame,
)
from egoseek.viewer.run_view import EpisodeTrack, write_summary
from egoseek.viewer.video import write_video

W, H = 640, 360  # the default view


def near(image: np.ndarray, colour: str, tolerance: int = 40) -> np.ndarray:
    """Pixels within ``tolerance`` (per channel) of a ``#rrggbb`` colour."""
    rgb = np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)])
    return np.all(np.abs(image.astype(int) - rgb) <= tolerance, axis=-1)


@pytest.fixture(scope="module")
def home():
    return make_home(0)


@pytest.fixture(scope="module")
def renderer(home):
    r = FrameRenderer(home)
    yield r
    r.close()


@pytest.fixture(scope="module")
def scenario(home):
    """A biped standing in free floor, the target on the floor 1.3 m ahead, what its camera sees."""
    fs = home.free_space
    rng = np.random.default_rng(0)
    for x, y in fs.sample_free(rng, 0.35, 200):
        ahead = np.array([[x + 1.3, y]])
        if fs.is_free(ahead, 0.35)[0]:
            break
    mg = make_generator("biped")
    state = np.array([x, y, 0.0, mg.camera_height, 0.0, 0.0])
    mg.reset(state)
    chunk = mg.generate(np.repeat(state[None], 4, axis=0), M=1)
    pose = Skeleton(chunk.joints[0], np.asarray(mg.parents), tuple(mg.joint_names))
    target = np.array([x + 1.3, y, 0.0])
    camera = DepthCamera(home.mesh, target_mesh=load_target())
    transform = np.eye(4)
    transform[:3, 3] = target
    camera.set_target(load_target(), transform)
    camera_pose = camera_pose_from_state([x, y, 0.0, mg.camera_height, -0.8, 0.0])
    depth, mask = camera.render(camera_pose)
    assert mask.any(), "the target should be in view"
    plan = np.array([[x + 0.15 * i, y + 0.05 * i, 0, 1.5, 0, 0] for i in range(11)])
    return {"pose": pose, "target": target, "depth": depth, "mask": mask,
            "camera_pose": camera_pose, "plan": plan}  # fmt: skip


def test_a_frame_is_the_view_and_the_depth_panel(renderer, scenario):
    frame = renderer.render(**scenario, caption="episode 1")
    assert frame.shape == (H, W + H, 3) and frame.dtype == np.uint8
    view, panel = frame[:, :W], frame[:, W:]
    assert view.std() > 20 and panel.std() > 20  # pictures, not blank


def test_the_character_is_drawn_at_the_centre_of_the_view(renderer, scenario):
    """The view looks at the character: its skeleton's colour fills the middle, nowhere else."""
    with_character = near(renderer.render(pose=scenario["pose"])[:, :W], COLOURS["skeleton"])
    without = near(renderer.render(camera_pose=scenario["camera_pose"])[:, :W], COLOURS["skeleton"])
    middle = np.zeros((H, W), bool)
    middle[H // 2 - 120 : H // 2 + 120, W // 2 - 80 : W // 2 + 80] = True
    elsewhere = ~middle
    h, w = renderer.minimap.image.shape[:2]
    elsewhere[: CAPTION + 2 + h, W - w - 4 :] = False  # the minimap marks the body in blue too
    assert with_character[middle].sum() > 150
    assert with_character[elsewhere].sum() < 10
    assert without[middle].sum() < 10


def test_target_plan_and_gaze_are_drawn(renderer, scenario):
    bare = renderer.render(pose=scenario["pose"])[:, :W]
    full = renderer.render(**scenario)[:, :W]
    for colour in ("target", "plan", "gaze"):
        added = near(full, COLOURS[colour], 30).sum() - near(bare, COLOURS[colour], 30).sum()
        assert added > 30, colour


def test_the_depth_panel_shows_the_target_mask_in_red(scenario):
    depth, mask = scenario["depth"], scenario["mask"]
    panel = depth_panel(depth, mask, 360)
    scale, top, left = 4, CAPTION, (360 - 4 * 84) // 2  # 84 px x 4 below the caption band
    rows, cols = np.nonzero(mask)
    pixels = panel[top + rows * scale + 1, left + cols * scale + 1]
    assert np.all(pixels[:, 0] > 150) and np.all(pixels[:, 1] < 110)  # red
    image = panel[top : top + 84 * scale, left : left + 84 * scale]
    assert near(image, "#e61e1e", 60).sum() <= mask.sum() * scale * scale  # red only there
    assert panel[:top].std() == 0  # the caption band is free
    assert depth_panel(None, None, 100).shape == (100, 100, 3)


def test_the_minimap_marks_the_target_where_it_is(renderer, scenario):
    minimap = renderer.minimap
    drawn = minimap.draw(target=scenario["target"])
    col, row = np.round(minimap.pixels(scenario["target"][:2])).astype(int)
    assert drawn[row, col, 0] > 180 and drawn[row, col, 1] < 90  # the red dot, at its place
    h, w = minimap.image.shape[:2]
    assert w == ViewConfig().minimap_width and 0.5 < h / w < 1.2  # the home's aspect (10 x 8 m)
    assert isinstance(minimap, MiniMap)


def test_without_a_character_the_view_shows_the_whole_home(renderer):
    frame = renderer.render()
    assert frame.shape == (H, W + H, 3) and frame[:, :W].std() > 20


def test_render_frame_takes_a_view_config(home, scenario):
    config = ViewConfig(width=320, height=180, depth_panel=False, minimap_width=0)
    frame = render_frame(home, scenario["pose"], scenario["plan"], config=config)
    assert frame.shape == (180, 320, 3)
    assert near(frame, COLOURS["skeleton"]).sum() > 20


def test_write_video_round_trip(tmp_path):
    frames = [np.full((75, 101, 3), 40 * i, np.uint8) for i in range(5)]  # odd sides: padded
    assert write_video(frames, tmp_path / "v.mp4", fps=5) == 5
    reader = __import__("imageio").v2.get_reader(tmp_path / "v.mp4")
    back = [f for f in reader.iter_data()]
    reader.close()
    assert len(back) == 5 and back[0].shape == (76, 102, 3)
    assert [int(round(f.mean() / 40)) for f in back] == [0, 1, 2, 3, 4]


def test_write_summary_draws_each_episode(home, tmp_path):
    tracks = [
        EpisodeTrack(1, [(i, 4.0 + 0.1 * i, 5.5) for i in range(20)], np.array([9.1, 3.6, 0.4]),
                     "success", 19, 1.9, 5.8),
        EpisodeTrack(2, [(i, 4.4, 5.0 - 0.1 * i) for i in range(30)], np.array([0.2, 6.7, 1.3]),
                     "timeout", 29, 2.9, 7.3),
    ]  # fmt: skip
    write_summary(home, tracks, tmp_path / "s.png")
    with Image.open(tmp_path / "s.png") as image:
        assert image.format == "PNG" and image.width > 700 and image.height > 400
        pixels = np.asarray(image.convert("RGB"))
    tab_blue, tab_orange = "#1f77b4", "#ff7f0e"  # matplotlib's first two colours
    assert near(pixels, tab_blue, 20).sum() > 200 and near(pixels, tab_orange, 20).sum() > 200
