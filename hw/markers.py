"""The markers on the objects: AprilTag families, as OpenCV's ArUco module knows them.

The cubes carry one tag per face; the simulator draws them (:mod:`sim.tags`) and perception
detects them (:mod:`agents.perception.tags`) from the same dictionary.
"""

from __future__ import annotations

from typing import Any

__all__ = ["FAMILIES", "opencv", "tag_dictionary"]

FAMILIES = {"36h11": "DICT_APRILTAG_36h11", "16h5": "DICT_APRILTAG_16h5"}


def opencv() -> Any:
    """The ``cv2`` module (OpenCV with the contrib ArUco module), or a clear ImportError: the
    one place the project imports OpenCV (the renderer and the detector both get it here)."""
    try:
        import cv2
    except ImportError:
        raise ImportError("AprilTags need OpenCV contrib: pip install -e '.[vision]'") from None
    return cv2


def tag_dictionary(family: str = "36h11") -> Any:
    """The ArUco dictionary of an AprilTag family; ValueError for an unknown one."""
    if family not in FAMILIES:
        raise ValueError(f"unknown tag family {family!r}; known: {', '.join(FAMILIES)}")
    cv2 = opencv()
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, FAMILIES[family]))
