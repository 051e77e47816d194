"""The motion generators by name: the registry that imports the implementations.

It sits apart from ``base`` (the interface every generator implements), so the implementations
import the base and nothing imports back in a circle (docs/architecture.md).
"""

from __future__ import annotations

from typing import Any

from .base import MotionGenerator

GENERATORS = ("fetch", "biped", "pfnn")


def make_generator(name: str, **kwargs: Any) -> MotionGenerator:
    """Build a motion generator by name: ``fetch``, ``biped`` or ``pfnn``.

    ``pfnn`` needs ``pfnn_weights=DIR`` (see docs/motion.md); other keyword arguments go to the
    generator's config. ``pfnn_weights`` is ignored by the other generators, so callers can pass
    their command line through unchanged.
    """
    weights = kwargs.pop("pfnn_weights", None)
    if name == "fetch":
        from .fetch import FetchGenerator

        return FetchGenerator(**kwargs)
    if name == "biped":
        from .biped import BipedGenerator

        return BipedGenerator(**kwargs)
    if name == "pfnn":
        from .pfnn import PFNNGenerator

        if weights is None:
            raise ValueError(
                "the pfnn motion generator needs its weights: pass --pfnn-weights DIR "
                "(a folder with W0_000.bin ... Ystd.bin; see docs/motion.md)"
            )
        return PFNNGenerator(weights, **kwargs)
    raise ValueError(f"unknown motion generator {name!r}; choose one of {', '.join(GENERATORS)}")
