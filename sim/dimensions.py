"""The abstract body's size and the free-space grid's cell, as plain numbers.

Their one definition: ``sim.agent.AgentConfig.body_radius`` defaults to ``BODY_RADIUS``, the
free-space grid (``sim.occupancy.FreeSpace``) to ``GRID_RESOLUTION``, scenes are built for
``SCENE_RADIUS``. A module with no imports, so that a node's ``Params`` can name them without
loading numpy (the launcher imports every node module it checks).
"""

BODY_RADIUS = 0.25
"""The abstract agent's cylinder radius (m): half an adult's shoulder width (about 0.45 m) plus a
little. Searchers' maps keep this clearance unless told the body they drive is wider; each motion
generator declares its own body's ``body_radius`` (fetch's base is wider)."""

GRID_RESOLUTION = 0.02
"""The free-space grid's cell (m): collision checks and shortest paths are computed on it."""

SAFETY_MARGIN = GRID_RESOLUTION
"""The clearance (m) collision checks add to ``body_radius``: one grid cell
(``AgentConfig.safety_margin`` None uses the cell of the grid at hand)."""

SCENE_RADIUS = BODY_RADIUS + SAFETY_MARGIN
"""The clearance (m) scenes are built and checked for: a home's free floor must be one region
where the body with its safety margin fits, and its targets must be reachable by it."""
