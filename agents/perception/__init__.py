"""Perception: a library the agents wrap and the experiments use, with no graph agent in it.

- :mod:`~agents.perception.tags`: AprilTag cubes on RGB-D frames (detection, corner
  refinement, square PnP with a depth check);
- :mod:`~agents.perception.scene`: tag observations into cube nodes under the camera, with
  hysteresis; a camera node's intrinsics;
- :mod:`~agents.perception.hands`: fingertips from MediaPipe landmarks and depth, a scripted
  pinch, the fingertip writer.

It may import :mod:`dsr` and :mod:`hw` (the camera model, the markers), never :mod:`sim`.
"""

__all__: list[str] = []
