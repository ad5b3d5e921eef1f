"""AprilTag cube poses from one RGB-D frame (OpenCV contrib's aruco module).

A frontal view of a small planar tag leaves its tilt ambiguous (IPPE's two solutions), so the
default pose comes from depth: the tag's plane is fitted to the depth pixels inside its image
quadrilateral (normal towards the camera), the tag's centre is where the ray through its image
centre meets that plane, and its in-plane rotation (yaw) comes from the tag's corners
projected onto the plane. The cube's centre lies half a cube behind the tag, along the normal.
Where depth is missing the pose falls back to ``solvePnP`` (IPPE_SQUARE). Poses are in the
camera frame (OpenCV convention, millimetres), as the graph's camera node holds them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsr.rtmath import Array
from hw.camera import Intrinsics, deproject
from hw.markers import opencv, tag_dictionary

__all__ = ["CubeTagEstimator", "TagObservation"]


@dataclass(frozen=True)
class TagObservation:
    tag_id: int
    corners: Array  # (4, 2) px: TL, TR, BR, BL of the black square
    pose: Array  # 4x4, the cube's centre in the camera frame (mm)
    method: str  # "depth" or "pnp"
    depth_pixels: int


def _unit(v: Array) -> Array:
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        raise ValueError("degenerate direction")
    return v / n


def _diagonal_centre(c: Array) -> Array:
    """The image of the square's centre: where its diagonals cross (projective-exact)."""
    p1, p3, p2, p4 = c[0], c[2], c[1], c[3]
    a = np.array([[p3[0] - p1[0], -(p4[0] - p2[0])], [p3[1] - p1[1], -(p4[1] - p2[1])]])
    s = np.linalg.solve(a, p2 - p1)[0]
    return p1 + s * (p3 - p1)  # type: ignore[no-any-return]


class CubeTagEstimator:
    """Detects tagged cubes in a frame and estimates each cube's pose in the camera frame."""

    def __init__(
        self,
        intrinsics: Intrinsics,
        *,
        family: str = "36h11",
        cube_mm: float = 40.0,
        black_mm: float = 30.0,
        min_depth_pixels: int = 30,
        refine: str = "apriltag",
        objects: Mapping[int, tuple[float, float]] | None = None,
    ) -> None:
        """``objects``: per tag id, (black square mm, depth of the object's centre behind the
        tag mm) for tags on other things than cubes (the top of a box); others are cubes."""
        cv2 = opencv()

        if not 0 < black_mm < cube_mm:
            raise ValueError("the tag's black square must be smaller than the cube face")
        self.intr = intrinsics
        self.cube_mm = cube_mm
        self.black_mm = black_mm
        self.min_depth_pixels = min_depth_pixels
        params = cv2.aruco.DetectorParameters()
        methods = {
            "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
            "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
            "none": cv2.aruco.CORNER_REFINE_NONE,
        }
        if refine not in methods:
            raise ValueError(f"refine must be one of {', '.join(methods)}")
        self._cv2 = cv2
        dictionary = tag_dictionary(family)
        # AprilTag refinement costs ~150 ms over a whole noisy 640x480 frame: find the tags with
        # sub-pixel corners first, then refine each one inside a crop around it
        params.cornerRefinementMethod = methods["subpix" if refine == "apriltag" else refine]
        self._detector = cv2.aruco.ArucoDetector(dictionary, params)
        self._refiner: Any = None
        if refine == "apriltag":
            fine = cv2.aruco.DetectorParameters()
            fine.cornerRefinementMethod = methods["apriltag"]
            self._refiner = cv2.aruco.ArucoDetector(dictionary, fine)
        self._objects = {int(k): (float(b), float(d)) for k, (b, d) in (objects or {}).items()}
        for b, d in self._objects.values():
            if b <= 0 or d < 0:
                raise ValueError("a tagged object needs a black square > 0 and a depth >= 0")

    def _spec(self, tag_id: int) -> tuple[float, float]:
        return self._objects.get(tag_id, (self.black_mm, self.cube_mm / 2))

    def detect(self, rgb: Array) -> list[tuple[int, Array]]:
        cv2 = self._cv2
        gray = rgb if rgb.ndim == 2 else cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None:
            return []
        found = [
            (int(i), np.asarray(c, np.float64).reshape(4, 2))
            for i, c in zip(ids.ravel(), corners, strict=True)
        ]
        if self._refiner is None:
            return found
        return [(i, self._refine(self._refiner, gray, i, c)) for i, c in found]

    @staticmethod
    def _refine(refiner: Any, gray: Array, tag_id: int, corners: Array) -> Array:
        h, w = gray.shape
        span = float(np.ptp(corners, axis=0).max())
        margin = 0.6 * span + 8
        x0, y0 = (max(int(v), 0) for v in corners.min(axis=0) - margin)
        x1 = int(min(corners[:, 0].max() + margin, w))
        y1 = int(min(corners[:, 1].max() + margin, h))
        fine, ids, _ = refiner.detectMarkers(np.ascontiguousarray(gray[y0:y1, x0:x1]))
        if ids is not None:
            for i, c in zip(ids.ravel(), fine, strict=True):
                if int(i) == tag_id:
                    # its corners come half a pixel off OpenCV's pixel-centre convention
                    # (measured on rendered tags: +0.5 px in u and v, tests/unit/test_vision)
                    return np.asarray(c, np.float64).reshape(4, 2) + [x0 - 0.5, y0 - 0.5]
        return corners  # the crop lost it: keep the sub-pixel corners

    def estimate(self, rgb: Array, depth_m: Array | None) -> list[TagObservation]:
        """Every tagged cube in the frame; ``depth_m`` aligned with ``rgb`` (0 = no reading)."""
        out = []
        for tag_id, corners in self.detect(rgb):
            pose, method, n = None, "pnp", 0
            black, behind = self._spec(tag_id)
            if depth_m is not None:
                pose, n = self._from_depth(corners, depth_m, behind)
                method = "depth"
            if pose is None:
                pose, method = self._from_pnp(corners, black, behind), "pnp"
            out.append(TagObservation(tag_id, corners, pose, method, n))
        return out

    # --- pose -------------------------------------------------------------------------------

    def _from_depth(
        self, corners: Array, depth_m: Array, behind: float
    ) -> tuple[Array | None, int]:
        cv2 = self._cv2
        h, w = depth_m.shape
        lo = np.floor(corners.min(axis=0)).astype(int)
        hi = np.ceil(corners.max(axis=0)).astype(int) + 1
        x0, y0 = max(lo[0], 0), max(lo[1], 0)
        x1, y1 = min(hi[0], w), min(hi[1], h)
        if x1 - x0 < 3 or y1 - y0 < 3:
            return None, 0
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        centre = corners.mean(axis=0)
        inner = centre + 0.9 * (corners - centre)  # keep clear of the face's edges
        cv2.fillConvexPoly(mask, np.rint(inner - [x0, y0]).astype(np.int32), 1)
        patch = depth_m[y0:y1, x0:x1]
        vs, us = np.nonzero((mask > 0) & (patch > 0))
        if len(us) < self.min_depth_pixels:
            return None, len(us)
        pts = deproject(self.intr, us + x0, vs + y0, patch[vs, us].astype(float) * 1000.0)
        c = pts.mean(axis=0)
        normal = np.linalg.svd(pts - c, full_matrices=False)[2][2]
        if normal @ c > 0:  # towards the camera
            normal = -normal

        def on_plane(px: Array) -> Array:
            ray = np.array(
                [(px[0] - self.intr.cx) / self.intr.fx, (px[1] - self.intr.cy) / self.intr.fy, 1.0]
            )
            point: Array = ray * (float(normal @ c) / float(normal @ ray))
            return point

        centre3 = on_plane(_diagonal_centre(corners))
        right = on_plane((corners[1] + corners[2]) / 2) - on_plane((corners[0] + corners[3]) / 2)
        x = _unit(right - (right @ normal) * normal)
        m = np.eye(4)
        m[:3, :3] = np.column_stack([x, np.cross(normal, x), normal])
        m[:3, 3] = centre3 - normal * behind
        return m, len(us)

    def _from_pnp(self, corners: Array, black: float, behind: float) -> Array:
        cv2 = self._cv2
        h = black / 2
        obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], np.float64)
        ok, rvec, tvec = cv2.solvePnP(
            obj, corners, self.intr.K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE
        )
        if not ok:
            raise ValueError("solvePnP failed on a detected tag")
        rot = cv2.Rodrigues(rvec)[0]
        m = np.eye(4)
        m[:3, :3] = rot
        m[:3, 3] = tvec.ravel() - rot[:, 2] * behind
        return m
