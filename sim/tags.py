"""AprilTag textures and tagged-cube meshes for the truth world's renderer.

PyBullet's ``GEOM_BOX`` visual does not map a whole texture onto each face, so a tagged cube is
a 24-vertex OBJ with per-face UVs over a 2x1 atlas: the tag (black square ``black`` inside a
white face ``size``) on the left half, plain white on the right half for the other faces. The
tag sits on the cube's top face (+z), its x axis along the cube's x axis. One OBJ + MTL + PNG per
(family, id, sizes), written once into a cache directory (textures on a shared OBJ get mixed
between bodies under some renderers).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from dsr.rtmath import Array
from hw.markers import opencv, tag_dictionary

__all__ = ["cache_dir", "tag_face_image", "tagged_box_obj", "tagged_cube_obj"]

_FACE_PX = 320


def tag_face_image(
    tag_id: int, family: str = "36h11", size_mm: float = 40.0, black_mm: float = 30.0
) -> Array:
    """A square grey image of one cube face: the tag's black square centred on white."""
    if not 0 < black_mm < size_mm:
        raise ValueError("the tag's black square must be smaller than the face")
    d = tag_dictionary(family)
    n_markers = int(d.bytesList.shape[0])
    if not 0 <= tag_id < n_markers:
        raise ValueError(f"tag id {tag_id} is not in family {family} (0..{n_markers - 1})")
    black_px = round(_FACE_PX * black_mm / size_mm)
    tag = opencv().aruco.generateImageMarker(d, tag_id, black_px, borderBits=1)
    face = np.full((_FACE_PX, _FACE_PX), 255, np.uint8)
    o = (_FACE_PX - black_px) // 2
    face[o : o + black_px, o : o + black_px] = tag
    return face


def _obj_text(half: tuple[float, float, float], mtl: str) -> str:
    # (normal axis, sign) -> the face's 4 corners, counter-clockwise seen from outside
    faces = {
        "+z": [(-1, 1, 1), (-1, -1, 1), (1, -1, 1), (1, 1, 1)],
        "-z": [(-1, 1, -1), (1, 1, -1), (1, -1, -1), (-1, -1, -1)],
        "+x": [(1, 1, 1), (1, -1, 1), (1, -1, -1), (1, 1, -1)],
        "-x": [(-1, -1, 1), (-1, 1, 1), (-1, 1, -1), (-1, -1, -1)],
        "+y": [(-1, 1, 1), (1, 1, 1), (1, 1, -1), (-1, 1, -1)],
        "-y": [(1, -1, 1), (-1, -1, 1), (-1, -1, -1), (1, -1, -1)],
    }
    normals = {
        "+z": (0, 0, 1),
        "-z": (0, 0, -1),
        "+x": (1, 0, 0),
        "-x": (-1, 0, 0),
        "+y": (0, 1, 0),
        "-y": (0, -1, 0),
    }
    # the top face: image top-left (row 0, col 0) at (-x, +y), so the tag's x axis is the cube's
    top_uv = [(0.0, 1.0), (0.0, 0.0), (0.5, 0.0), (0.5, 1.0)]
    white_uv = [(0.6, 0.9), (0.6, 0.1), (0.9, 0.1), (0.9, 0.9)]
    lines = [f"mtllib {mtl}", "o tagged_cube"]
    vts: list[str] = []
    fs: list[str] = []
    for k, (name, corners) in enumerate(faces.items()):
        for c in corners:
            lines.append(
                "v {:.6f} {:.6f} {:.6f}".format(*(h * s for h, s in zip(half, c, strict=True)))
            )
        for uv in top_uv if name == "+z" else white_uv:
            vts.append("vt {:.4f} {:.4f}".format(*uv))
        lines.append("vn {} {} {}".format(*normals[name]))
        i = 4 * k + 1
        n = k + 1
        fs.append(f"f {i}/{i}/{n} {i + 1}/{i + 1}/{n} {i + 2}/{i + 2}/{n}")
        fs.append(f"f {i}/{i}/{n} {i + 2}/{i + 2}/{n} {i + 3}/{i + 3}/{n}")
    return "\n".join([*lines, *vts, "usemtl tag", *fs, ""])


def cache_dir(what: str) -> Path:
    """A directory for generated assets (``$CORTEX_CACHE`` or a per-user temp directory)."""
    root = os.environ.get("CORTEX_CACHE") or os.path.join(
        tempfile.gettempdir(), f"cortex-{os.getuid()}"
    )
    path = Path(root) / what
    path.mkdir(parents=True, exist_ok=True)
    return path


def _write_once(path: Path, data: bytes) -> None:
    if path.exists():
        return
    tmp = path.with_suffix(path.suffix + f".{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)  # atomic: concurrent writers of the same file agree


def tagged_cube_obj(
    tag_id: int, family: str = "36h11", size_mm: float = 40.0, black_mm: float = 30.0
) -> Path:
    """The path of an OBJ (with its MTL and PNG) of a cube with this tag on its top face."""
    return tagged_box_obj(tag_id, (size_mm, size_mm, size_mm), family, black_mm)


def tagged_box_obj(
    tag_id: int, size_mm: tuple[float, float, float], family: str = "36h11", black_mm: float = 30.0
) -> Path:
    """The same for a closed box of ``size_mm`` (x, y, z), centred on its origin, whose square
    top face carries the tag (the visual of an inverted open box seen from above)."""
    cv2 = opencv()
    sx, sy, sz = size_mm
    if abs(sx - sy) > 1e-9 or min(size_mm) <= 0:
        raise ValueError("a tagged box needs a square top face and a positive size")
    stem = f"{family}_{tag_id}_{sx:g}x{sz:g}_{black_mm:g}"
    d = cache_dir("tags")
    obj = d / f"{stem}.obj"
    if obj.exists() and obj.with_suffix(".png").exists() and obj.with_suffix(".mtl").exists():
        return obj  # written by an earlier body, trial or process: no need to encode again
    atlas = np.full((_FACE_PX, 2 * _FACE_PX), 255, np.uint8)
    atlas[:, :_FACE_PX] = tag_face_image(tag_id, family, sx, black_mm)
    ok, png = cv2.imencode(".png", atlas)
    if not ok:
        raise RuntimeError("could not encode the tag texture")
    _write_once(d / f"{stem}.png", png.tobytes())
    mtl = f"newmtl tag\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nmap_Kd {stem}.png\n"
    _write_once(d / f"{stem}.mtl", mtl.encode())
    half = (sx / 2000.0, sy / 2000.0, sz / 2000.0)
    _write_once(obj, _obj_text(half, f"{stem}.mtl").encode())
    return obj
