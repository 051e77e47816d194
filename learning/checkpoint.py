"""Loading policy and training files without running code from them.

``torch.load(..., weights_only=False)`` unpickles whatever a file asks for, so a crafted
``policy.pt`` runs code before anything can say it is not a policy. :func:`load_checkpoint` uses
``weights_only=True`` (tensors, numbers, strings, lists, dicts) and allows only the numpy
globals a training checkpoint needs for its replay arrays. A file that asks for anything else is
refused with :class:`UnsafeCheckpointError`, a one-line message naming what it asked for.
:class:`PolicyError` is what loading (and using) a policy raises when a name or file cannot be
used; it lives here, below every module that loads or checks a policy.
"""

from __future__ import annotations

import os
import pickle
import re
from typing import Any


class PolicyError(ValueError):
    """A policy name or file that cannot be used; the message says how to fix it."""


class UnsafeCheckpointError(ValueError):
    """A torch file that would import or call something besides tensors, numbers and arrays."""


def _numpy_globals() -> list:
    """What pickled numpy arrays and scalars need (the replay buffer in checkpoint.pt)."""
    import numpy as np

    try:
        from numpy._core import multiarray  # numpy 2
    except ImportError:  # pragma: no cover - numpy 1.26
        from numpy.core import multiarray
    dtypes = [
        cls
        for name, cls in vars(np.dtypes).items()
        if isinstance(cls, type) and issubclass(cls, np.dtype) and name != "ObjectDType"
    ]  # an array of Python objects is not data: leave it refused
    return [multiarray._reconstruct, multiarray.scalar, np.ndarray, np.dtype, bytes, *dtypes]


def load_checkpoint(path: str | os.PathLike, map_location: Any = None) -> Any:
    """``torch.load(path, weights_only=True)`` with numpy arrays allowed; raises
    :class:`UnsafeCheckpointError` for a file that would run code."""
    import torch

    with torch.serialization.safe_globals(_numpy_globals()):
        try:
            return torch.load(path, map_location=map_location, weights_only=True)
        except pickle.UnpicklingError as exc:
            text = str(exc)
            asked = re.search(r"GLOBAL ([\w.]+)|but got <class '([\w.]+)'>", text)
            if asked is None:  # not a pickle at all: a text file, a cut-off file
                problem = re.search(r"WeightsUnpickler error: \s*(.+)", text)
                raise pickle.UnpicklingError(problem.group(1) if problem else text) from None
            raise UnsafeCheckpointError(refusal(path, asked.group(1) or asked.group(2))) from None


def refusal(path: str | os.PathLike, asked: str) -> str:
    """One line for a refused file, naming the global it asked for."""
    return (
        f"{path} was refused: it asks to load {asked}, which could run code; egoseek loads "
        "only tensors, numbers and numpy arrays from a file (weights_only=True). Use a "
        "policy.pt or checkpoint.pt written by `egoseek train`"
    )
