"""Motion generators (fetch, biped, pfnn) and the online replanner (the paper's Algorithm 1).

``make_generator(name, pfnn_weights=None, **config)`` builds a generator; ``Replanner`` runs
Algorithm 1 on injected render/policy/step callables. See docs/motion.md. Names are imported
on first use, so the CLI does not pay for numpy at start-up.
"""

from __future__ import annotations

from egoseek.lazy import lazy_exports

_EXPORTS = {
    "GENERATORS": "generators",
    "STEP_DT": "base",
    "MotionChunk": "base",
    "MotionGenerator": "base",
    "make_generator": "generators",
    "Cycle": "replanner",
    "Replanner": "replanner",
    "ReplannerConfig": "replanner",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
