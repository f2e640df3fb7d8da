"""The walker's camera: a pinhole at 0.45 m, facing back at the user, pitched down 35°.

Walker frame: x ahead (the user is behind, at negative x), y left, z up, origin on the floor
under the camera.  Camera frame: X right in the image (the walker's left, so the user's left leg
appears on the right, as in a mirror), Y down in the image, Z along the optical axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from walkintent.data.schema import CameraInfo

HEIGHT_M = 0.45
PITCH_DEG = 35.0
FOCAL_PER_PIXEL = 0.65  # fx = fy = 0.65 × side: about 75° field of view
FPS = 30.0


def make_camera(size: int) -> CameraInfo:
    f = FOCAL_PER_PIXEL * size
    return CameraInfo(
        fps=FPS,
        width=size,
        height=size,
        fx=f,
        fy=f,
        cx=size / 2,
        cy=size / 2,
        height_m=HEIGHT_M,
        pitch_deg=PITCH_DEG,
    )


def crop_roi(size: int) -> tuple[int, int, int, int]:
    """The region between the walker's handles where the legs are (x, y, w, h)."""
    x, y = round(size / 4), round(size / 10)
    return x, y, size - 2 * x, size - y


@dataclass(frozen=True)
class Geometry:
    """Camera axes in walker coordinates and the intrinsics."""

    camera: CameraInfo

    @property
    def pitch(self) -> float:
        return float(np.deg2rad(self.camera.pitch_deg))

    def rotation(self) -> np.ndarray:
        """Rows: the camera's X, Y, Z axes in walker coordinates."""
        c, s = np.cos(self.pitch), np.sin(self.pitch)
        return np.array([[0.0, 1.0, 0.0], [s, 0.0, -c], [-c, 0.0, -s]])

    def to_camera(self, walker_pts: np.ndarray) -> np.ndarray:
        """Walker-frame points [..., 3] to camera coordinates [..., 3] (metres)."""
        rel = walker_pts - np.array([0.0, 0.0, self.camera.height_m])
        return rel @ self.rotation().T

    def project(self, cam_pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates [..., 2] and depth Z [...] of camera-frame points."""
        cam = self.camera
        z = np.maximum(cam_pts[..., 2], 1e-3)
        u = cam.cx + cam.fx * cam_pts[..., 0] / z
        v = cam.cy + cam.fy * cam_pts[..., 1] / z
        return np.stack([u, v], axis=-1), z

    def rays(self) -> np.ndarray:
        """Per-pixel ray (x/z, y/z, 1) in camera coordinates, at pixel centres [H, W, 3]."""
        cam = self.camera
        u = (np.arange(cam.width) + 0.5 - cam.cx) / cam.fx
        v = (np.arange(cam.height) + 0.5 - cam.cy) / cam.fy
        uu, vv = np.meshgrid(u, v)
        return np.stack([uu, vv, np.ones_like(uu)], axis=-1)

    def floor_homography(self) -> np.ndarray:
        """3×3 map from walker-frame floor points (x, y, 1) to pixels (u, v, 1)."""
        cam = self.camera
        k = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1.0]])
        r = self.rotation()
        t = -r @ np.array([0.0, 0.0, cam.height_m])
        return k @ np.column_stack([r[:, 0], r[:, 1], t])
