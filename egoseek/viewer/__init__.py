"""Pictures and video of a search run, offscreen (pyvista): the viewer node's and the demo's.

``frames`` draws one frame from arrays (the home, the character, its plan and gaze, the depth
beside it) and writes video; ``run_view`` turns the pipeline's messages, live or from a log, into
those frames and a summary picture. It sits above the simulation, the motion generators and the
logs it draws from, so it lives here rather than in ``sim/`` (docs/architecture.md).
"""
