"""PFNN's weights fail on one line naming the file, PFNN keeps to a plan within the issue's 5 cm
without skating more than the network alone, and ``egoseek bench motion`` reports both.

The weights are non-commercial and never copied: tests read them from ``../shared/pfnn`` and
build broken folders out of symlinks to them (nothing is written but the broken file).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from egoseek.cli import main
from egoseek.motion import make_generator
from egoseek.motion.measures import bench_plans, foot_skating, measure, path_distance
from egoseek.motion.pfnn import MEASURED_SWAY
from egoseek.motion.pfnn_weights import PARENTS, WEIGHT_FILES, PFNNWeightsError, load_weights

PFNN_DIR = Path(__file__).resolve().parents[2] / "shared" / "pfnn" / "network"
needs_pfnn = pytest.mark.skipif(
    not PFNN_DIR.is_dir(),
    reason=f"PFNN weights not found at {PFNN_DIR} (non-commercial licence: not shipped)",
)


def linked_folder(tmp: Path, replace: dict[str, np.ndarray | None]) -> Path:
    """A copy of the weights folder made of symlinks, with ``replace``'s files written
    (``None``: left out)."""
    folder = tmp / "network"
    folder.mkdir()
    for source in PFNN_DIR.iterdir():
        if source.name not in replace:
            (folder / source.name).symlink_to(source)
    for name, array in replace.items():
        if array is not None:
            array.astype("<f4").tofile(folder / name)
    return folder


def one_line_error(folder: Path) -> str:
    with pytest.raises(PFNNWeightsError) as caught:
        load_weights(folder)
    message = str(caught.value)
    assert "\n" not in message
    return message


@needs_pfnn
def test_a_missing_file_is_named_with_the_layout(tmp_path):
    message = one_line_error(linked_folder(tmp_path, {"W2_049.bin": None}))
    assert "W2_049.bin is missing" in message and "W2_*.bin (311x512)" in message


@needs_pfnn
def test_a_file_of_another_shape_is_named_with_the_size_expected(tmp_path):
    message = one_line_error(linked_folder(tmp_path, {"b1_007.bin": np.zeros(256)}))
    assert "b1_007.bin has 1024 bytes, expected 2048 (512 float32)" in message


@needs_pfnn
def test_another_networks_skeleton_or_units_are_refused(tmp_path):
    parents = np.array(PARENTS, np.float32)
    parents[5] = 3  # the toe hangs off the knee: another character
    first = tmp_path / "a"
    first.mkdir()
    message = one_line_error(linked_folder(first, {"character_parents.bin": parents}))
    assert "character_parents.bin holds another skeleton's parents" in message
    ymean = np.fromfile(PFNN_DIR / "Ymean.bin", "<f4") / 100.0  # the same network in metres
    second = tmp_path / "b"
    second.mkdir()
    message = one_line_error(linked_folder(second, {"Ymean.bin": ymean}))
    assert "Ymean.bin puts the mean pose's hips" in message and "centimetres" in message


@needs_pfnn
def test_values_that_are_not_finite_are_named(tmp_path):
    xstd = np.fromfile(PFNN_DIR / "Xstd.bin", "<f4")
    xstd[3] = np.nan
    message = one_line_error(linked_folder(tmp_path, {"Xstd.bin": xstd}))
    assert "Xstd.bin holds NaN or infinite values" in message


@needs_pfnn
def test_the_cli_says_the_one_line_and_exits_2(tmp_path, capsys):
    folder = linked_folder(tmp_path, {"Xmean.bin": np.zeros(WEIGHT_FILES["Xmean.bin"][0] - 1)})
    assert main(["bench", "motion", "--pfnn-weights", str(folder)]) == 2
    err = capsys.readouterr().err.strip()
    assert "Xmean.bin has 1364 bytes, expected 1368" in err and len(err.splitlines()) == 1


def test_foot_skating_is_the_mean_speed_of_planted_feet():
    frames = np.zeros((4, 2, 3))
    frames[:, 0, 0] = [0.0, 0.01, 0.02, 0.5]  # foot 0 slides 1 cm a frame, then is lifted
    frames[:, 1, 1] = [0.0, 0.0, 0.0, 0.0]  # foot 1 stays put
    contacts = np.array([[1, 1], [1, 1], [1, 1], [0, 1]])
    # foot 0: two held frames at 60 cm/s; foot 1: three at 0
    assert foot_skating(frames, contacts, [0, 1]) == pytest.approx(2 * 60.0 / 5)


def test_path_distance_is_to_the_polyline():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    points = np.array([[0.5, 0.2], [1.3, 0.5], [2.0, 2.0]])
    assert path_distance(points, path) == pytest.approx([0.2, 0.3, np.hypot(1.0, 1.0)])


def test_the_procedural_biped_tracks_every_bench_plan_without_skating():
    row = measure(make_generator("biped"))
    for name in bench_plans():
        assert row[f"{name}_position_error_m"] < 0.005
    assert row["skating_cm_s"] < 0.5


@needs_pfnn
def test_pfnn_keeps_to_the_plan_and_skates_no_more_than_the_network_alone():
    shipped = measure(make_generator("pfnn", pfnn_weights=PFNN_DIR))
    alone = measure(
        make_generator("pfnn", pfnn_weights=PFNN_DIR, root_correction=False, foot_lock=False)
    )
    for plan in ("line", "arc"):  # the target: at most 5 cm after 3.6 s
        assert shipped[f"{plan}_position_error_m"] < 0.05
        assert alone[f"{plan}_position_error_m"] > 0.05  # what the correction is for
    assert shipped["skating_cm_s"] <= alone["skating_cm_s"]
    assert shipped["sway_m"] < alone["sway_m"]
    # the plans' margin is the measured sway: not less, and not stale (1 cm more at most)
    assert shipped["sway_m"] <= MEASURED_SWAY < shipped["sway_m"] + 0.01


def test_bench_motion_reports_tracking_and_skating_per_generator(capsys):
    assert main(["bench", "motion", "--repeats", "1", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert set(rows) == {"fetch", "biped"}
    assert rows["fetch"]["skating_cm_s"] is None  # wheels roll
    assert rows["biped"]["skating_cm_s"] < 0.5
    assert rows["biped"]["arc_position_error_m"] < 0.005


@needs_pfnn
def test_pfnn_keeps_its_footprint_out_of_a_wall_the_plan_walks_into():
    gen = make_generator("pfnn", pfnn_weights=PFNN_DIR)
    gen.keep_free(lambda xy: 1.0 - np.asarray(xy)[:, 0])  # furniture beyond x = 1 m
    plan = bench_plans()["line"]  # walks to x = 2.9 m
    gen.reset(plan[0])
    chunk = gen.generate(plan, len(plan) - 1, dense=True)
    assert chunk.frames_roots[:, 0].max() < 1.0 - gen.body_radius + 0.01
    assert chunk.frames_roots[-1, 0] > 0.7  # it walked up to the wall
