"""The simulated world: scenes, the depth+mask camera, the abstract agent and the search task.

Names are imported lazily, so ``import egoseek.sim`` stays cheap for the CLI. The mask
feature vector lives in ``egoseek.sim.mask_features`` (a module of that name cannot also be a
lazy export here).
"""

from __future__ import annotations

from egoseek.lazy import lazy_exports

_EXPORTS = {
    "Scene": "scene",
    "Surface": "scene",
    "Room": "scene",
    "make_home": "home",
    "load_scene": "mesh_scene",
    "FreeSpace": "occupancy",
    "load_target": "targets",
    "place_target": "targets",
    "DepthCamera": "render",
    "camera_pose_from_state": "render",
    "AbstractAgent": "agent",
    "AgentConfig": "agent",
    "SearchEnv": "task",
    "EnvConfig": "task",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
