"""Search policies: SAC+CURL (the paper's recipe), the CPU recipe, baselines and evaluation.

``from egoseek.learning import load_policy``; names are imported lazily, so that importing the
package (the CLI, the launcher's parameter check) does not import torch.
"""

from __future__ import annotations

from egoseek.lazy import lazy_exports

_EXPORTS = {
    "load_policy": "policy",
    "LearnedPolicy": "policy",
    "PolicyError": "checkpoint",
    "Config": "sac_config",
    "SacCurl": "sac_curl",
    "paper": "sac_config",
    "cpu": "sac_config",
    "Trainer": "train",
    "FrontierPolicy": "baselines",
    "NoisyPolicy": "baselines",
    "RandomPolicy": "baselines",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
