"""The published PFNN weights (Holden, Komura, Saito 2017): loading and checking them.

The weights are *not* part of egoseek (their licence allows academic and non-commercial use
only): the user names the demo's ``network`` folder. The files are raw little-endian float32,
50 phases per layer (layout in ``WEIGHT_FILES`` and docs/motion.md). They load once per process
(about 118 MB) into stacked arrays, so a forward pass is three matrix-vector products.

Every problem with a folder is one :class:`PFNNWeightsError` line naming the file and what was
expected: a missing file, a file of the wrong size (another shape), values that are not finite,
another skeleton's ``character_parents.bin``, or normalisation that is not PFNN's (zero spreads,
a mean pose that is not a standing person in centimetres).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

XDIM, YDIM, HDIM, PHASES, NJ = 342, 311, 512, 50, 31

# file -> shape (per phase where the name has {:03d})
WEIGHT_FILES = {
    "W0_{:03d}.bin": (HDIM, XDIM),
    "W1_{:03d}.bin": (HDIM, HDIM),
    "W2_{:03d}.bin": (YDIM, HDIM),
    "b0_{:03d}.bin": (HDIM,),
    "b1_{:03d}.bin": (HDIM,),
    "b2_{:03d}.bin": (YDIM,),
    "Xmean.bin": (XDIM,),
    "Xstd.bin": (XDIM,),
    "Ymean.bin": (YDIM,),
    "Ystd.bin": (YDIM,),
    "character_parents.bin": (NJ,),
}

# The 31 joints of the PFNN character (the CMU skeleton its data was retargeted to).
JOINT_NAMES = (
    "Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
    "RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
    "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase", "LeftHandIndex1", "LThumb",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightFingerBase", "RightHandIndex1", "RThumb",
)  # fmt: skip
PARENTS = (
    -1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9, 0, 11, 12, 13, 14, 15,
    13, 17, 18, 19, 20, 21, 20, 13, 24, 25, 26, 27, 28, 27,
)  # fmt: skip
OUT_POS = 8 + 4 * 6  # joint positions in Y (after the root, phase, contacts and trajectory)
HIPS_HEIGHT_CM = (60.0, 130.0)  # the mean pose's hips above the floor: a person, in centimetres


class PFNNWeightsError(ValueError):
    """The weights folder is missing, incomplete, or holds files that are not PFNN's."""


LAYOUT = (
    "expected the PFNN demo's network folder: W0_000.bin..W0_049.bin (512x342), "
    "W1_*.bin (512x512), W2_*.bin (311x512), b0_*/b1_* (512), b2_* (311), "
    "Xmean/Xstd (342), Ymean/Ystd (311), character_parents.bin (31), raw little-endian "
    "float32 (see docs/motion.md)"
)


def _files() -> list[tuple[str, tuple[int, ...]]]:
    """Every file of the folder with its shape, the small ones first."""
    small = [(name, shape) for name, shape in WEIGHT_FILES.items() if "{" not in name]
    per_phase = [
        (pattern.format(i), shape)
        for pattern, shape in WEIGHT_FILES.items()
        if "{" in pattern
        for i in range(PHASES)
    ]
    return small + per_phase


def _check_sizes(directory: Path) -> None:
    """Every file present with its shape's size, before anything is read: a wrong or partial
    folder fails at once, without reading 118 MB first."""
    for name, shape in _files():
        path = directory / name
        expected = int(np.prod(shape)) * 4
        if not path.is_file():
            raise PFNNWeightsError(f"PFNN weights: {path} is missing; {LAYOUT}")
        size = path.stat().st_size
        if size != expected:
            raise PFNNWeightsError(
                f"PFNN weights: {path} has {size} bytes, expected {expected} "
                f"({'x'.join(map(str, shape))} float32); {LAYOUT}"
            )


def _read(directory: Path, name: str, shape: tuple[int, ...]) -> np.ndarray:
    path = directory / name
    array = np.fromfile(path, dtype="<f4").reshape(shape)
    if not np.all(np.isfinite(array)):
        raise PFNNWeightsError(f"PFNN weights: {path} holds NaN or infinite values")
    return array


@dataclass(frozen=True)
class PFNNWeights:
    """The network, stacked per phase: ``W0[50, 512, 342]`` and so on."""

    W0: np.ndarray
    W1: np.ndarray
    W2: np.ndarray
    b0: np.ndarray
    b1: np.ndarray
    b2: np.ndarray
    Xmean: np.ndarray
    Xstd: np.ndarray
    Ymean: np.ndarray
    Ystd: np.ndarray
    parents: np.ndarray

    def forward(self, x: np.ndarray, phase: float) -> np.ndarray:
        """``Y`` for input ``X[342]`` at ``phase`` (radians): constant mode, ELU, denormalised."""
        i = int(PHASES * (phase % (2 * math.pi)) / (2 * math.pi)) % PHASES
        h = _elu(self.W0[i] @ ((x - self.Xmean) / self.Xstd) + self.b0[i])
        h = _elu(self.W1[i] @ h + self.b1[i])
        return (self.W2[i] @ h + self.b2[i]) * self.Ystd + self.Ymean


def _elu(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))


_CACHE: dict[str, PFNNWeights] = {}


def load_weights(directory: str | os.PathLike) -> PFNNWeights:
    """Load (once per process) the PFNN weights from ``directory``; one-line errors if they are
    not there or not PFNN's (module docstring)."""
    directory = Path(directory).expanduser()
    if not directory.is_dir():
        raise PFNNWeightsError(
            f"PFNN weights: {directory} is not a directory; pass --pfnn-weights DIR; {LAYOUT}"
        )
    key = str(directory.resolve())
    if key not in _CACHE:
        _CACHE[key] = _load(directory)
    return _CACHE[key]


def _load(directory: Path) -> PFNNWeights:
    """Sizes, then the small files (skeleton, normalisation: another network's folder fails
    here), then the per-phase layers."""
    _check_sizes(directory)
    small = {
        name.removesuffix(".bin"): _read(directory, name, shape)
        for name, shape in WEIGHT_FILES.items()
        if "{" not in name
    }
    _check_parents(directory, small.pop("character_parents"))
    _check_normalisation(directory, **small)
    layers = {
        pattern.split("_{")[0]: np.stack(
            [_read(directory, pattern.format(i), shape) for i in range(PHASES)]
        )
        for pattern, shape in WEIGHT_FILES.items()
        if "{" in pattern
    }
    return PFNNWeights(parents=np.array(PARENTS, np.int32), **layers, **small)


def _check_parents(directory: Path, parents: np.ndarray) -> None:
    """The skeleton is the demo character's: another character's network has other parents."""
    if not np.array_equal(parents, np.array(PARENTS, np.float32)):
        raise PFNNWeightsError(
            f"PFNN weights: {directory / 'character_parents.bin'} holds another skeleton's "
            f"parents {parents.astype(int).tolist()}; expected the PFNN demo character's "
            f"31-joint CMU skeleton {list(PARENTS)}"
        )


def _check_normalisation(
    directory: Path, Xmean: np.ndarray, Xstd: np.ndarray, Ymean: np.ndarray, Ystd: np.ndarray
) -> None:
    """Spreads that can divide, and a mean pose that is PFNN's standing person in centimetres
    (another network's folder of the same sizes fails here)."""
    for name, spread in (("Xstd", Xstd), ("Ystd", Ystd)):
        if spread.min() <= 0:
            raise PFNNWeightsError(
                f"PFNN weights: {directory / (name + '.bin')} holds zeros or negatives; "
                "expected the spread of each input (output), all positive"
            )
    hips = float(Ymean[OUT_POS + 1])  # the mean pose's hips height (y is up)
    if not HIPS_HEIGHT_CM[0] <= hips <= HIPS_HEIGHT_CM[1]:
        raise PFNNWeightsError(
            f"PFNN weights: {directory / 'Ymean.bin'} puts the mean pose's hips {hips:.3g} "
            f"above the floor; expected {HIPS_HEIGHT_CM[0]:.0f}-{HIPS_HEIGHT_CM[1]:.0f} "
            "(a standing person in centimetres, as the published network)"
        )
