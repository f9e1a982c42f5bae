"""Video → keypoint directives: monocular (MediaPipe world landmarks), multi-view (triangulated image
landmarks of calibrated cameras), or precomputed keypoint arrays.

Monocular: MediaPipe's world landmarks are metres, hip-centred, in camera axes (y down) and carry no root
translation. The root translation is recovered per frame by least squares: the translation that puts the
metric body where its image landmarks are under the camera's pinhole K (from a calibration, or assumed: 60°
across the longer image side). Measured on the Pose2Sim demo against its 4-view triangulation (person ~3.2 m
from the camera): mean root error 8 / 13 / 22 / 9 cm for cam01-04 with the calibrated K, 7 / 14 / 25 / 11 cm with
the assumed one. The up axis is estimated from the body over time (the mean direction from the ankles' midpoint
to the shoulders' midpoint, i.e. gravity for a person who stands or walks), the forward axis is the camera's
viewing direction flattened onto the floor, the floor comes from the ankles. With root_translation=False the
directive gives root-relative body positions, the pelvis height and the heading instead of global positions.

Multi-view: synchronised views with a Qualisys calibration (.qca.txt). The file's rotation is read transposed
(it is stored by column), its translation is the camera centre in mm, and the camera frame is turned 180° about
x into OpenCV's (y down, z forward); this convention gives a median reprojection error of 17 px on the Pose2Sim
demo (1080×1920 images) where the other seven give 84 px or more. Each landmark is undistorted and triangulated
(linear DLT) from every view where its visibility is at least `min_visibility`, needing two views.

Occluded or low-visibility joints are masked per frame; positions are smoothed, resampled to 30 Hz, and frames
before the first and after the last detection are dropped.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mhc.convert.keypoints import JOINT_COUNTS, check_skeleton, floor_and_scale, keypoint_directive, map_to_bodies
from mhc.directive import Directive

MIN_VISIBILITY = 0.5
ASSUMED_FOV = 60.0  # degrees across the longer image side, for a camera with no calibration
_CAMERA_FLIP = np.diag([1.0, -1.0, -1.0])


@dataclass
class Landmarks:
    """One view's landmarks: world (T, K, 3) metres or None, image (T, K, 2) pixels, visibility (T, K)."""

    world: np.ndarray | None
    image: np.ndarray | None
    visibility: np.ndarray
    fps: float
    source: str
    skeleton: str = "mediapipe33"
    size: tuple[int, int] | None = None  # image width, height (pixels)


def read_landmarks(path: str | Path, skeleton: str | None = None, fps: float | None = None) -> Landmarks:
    """A MediaPipe output .npz (world_landmarks, image_landmarks, visibility, fps, image_size_wh), or a plain
    keypoint array (.npy (T, K, 3), or .npz with `keypoints` and optional `visibility`) of a named joint map."""
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
        arrays = {k: data[k] for k in data.files} if hasattr(data, "files") else {"keypoints": data}
    except FileNotFoundError:
        raise ValueError(f"{path}: no such keypoint file") from None
    except Exception as exc:
        raise ValueError(f"{path}: not a readable keypoint file ({type(exc).__name__}: {exc})") from None
    if "world_landmarks" in arrays:
        size = arrays["image_size_wh"].astype(np.float64)
        image = arrays["image_landmarks"][..., :2].astype(np.float64) * size
        vis = np.where(arrays["detected"][:, None], arrays["visibility"], 0.0)
        world = arrays["world_landmarks"].astype(np.float64)
        return Landmarks(np.nan_to_num(world), np.nan_to_num(image), np.nan_to_num(vis),
                         float(arrays["fps"]), str(path), size=(int(size[0]), int(size[1])))  # fmt: skip
    if "keypoints" not in arrays:
        raise ValueError(f"{path}: expected MediaPipe landmarks or a `keypoints` array, found {sorted(arrays)}")
    if skeleton is None:
        raise ValueError(f"{path}: a plain keypoint array needs --joint-map ({', '.join(JOINT_COUNTS)})")
    points = np.asarray(arrays["keypoints"], dtype=np.float64)
    check_skeleton(skeleton, points)
    vis = arrays.get("visibility", np.isfinite(points).all(-1).astype(np.float64))
    return Landmarks(np.nan_to_num(points), None, np.asarray(vis, dtype=np.float64), float(fps or 30.0), str(path),
                     skeleton)  # fmt: skip


def _estimate_axes(world: np.ndarray, valid: np.ndarray, skeleton: str) -> np.ndarray:
    """Rotation (3, 3) from camera axes to z-up (x: the camera's view direction on the floor)."""
    pos, given = map_to_bodies(world, valid, skeleton)
    from mhc.humanoid import spec

    neck, feet = spec.body_index("head"), [spec.body_index("right_foot"), spec.body_index("left_foot")]
    ok = given[:, neck] & given[:, feet].all(1)
    if ok.sum() < 1:
        raise ValueError("cannot estimate the up axis: no frame shows the shoulders and both ankles")
    up = (pos[ok, neck] - pos[ok][:, feet].mean(1)).mean(0)
    up /= np.linalg.norm(up)
    view = np.array([0.0, 0.0, 1.0]) - up[2] * up
    x = view / np.linalg.norm(view)
    return np.stack((x, np.cross(up, x), up))


def assumed_intrinsics(size: tuple[int, int], fov_deg: float = ASSUMED_FOV) -> np.ndarray:
    """K of an unknown camera: principal point at the image centre, `fov_deg` across the longer image side."""
    w, h = size
    f = (max(w, h) / 2) / np.tan(np.radians(fov_deg) / 2)
    return np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]])


def camera_translation(lm: Landmarks, K: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the translation (T, 3) that puts the hip-centred world landmarks where the image landmarks
    are under the pinhole K (linear least squares over the valid joints; the rotation is MediaPipe's own, camera
    axes), and whether the frame had enough joints (T,)."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    t, ok = np.zeros((lm.world.shape[0], 3)), valid.sum(1) >= 4
    for f in np.flatnonzero(ok):
        X, uv = lm.world[f, valid[f]], lm.image[f, valid[f]]
        du, dv = uv[:, 0] - cx, uv[:, 1] - cy
        zeros = np.zeros_like(du)
        A = np.concatenate([np.stack((np.full_like(du, fx), zeros, -du), 1), np.stack((zeros, np.full_like(dv, fy), -dv), 1)])
        b = np.concatenate([du * X[:, 2] - fx * X[:, 0], dv * X[:, 2] - fy * X[:, 1]])
        t[f] = np.linalg.lstsq(A, b, rcond=None)[0]
    return t, ok


def monocular_directive(lm: Landmarks, min_visibility: float = MIN_VISIBILITY, scale: bool = True,
                        K: np.ndarray | None = None, root_translation: bool = True) -> Directive:  # fmt: skip
    """A directive from one view (see the module docstring): global positions with the root translation from the
    image landmarks and K (assumed from the image size when not given), or root-relative ones."""
    valid = lm.visibility >= min_visibility
    if lm.world is None:
        raise ValueError(f"{lm.source}: no 3D landmarks")
    provenance = {"source": lm.source, "joint_map": lm.skeleton, "min_visibility": min_visibility}
    points, root_relative = lm.world, False
    if lm.skeleton == "mediapipe33":
        axes = _estimate_axes(lm.world, valid, lm.skeleton)
        root_relative = not root_translation or lm.image is None or (K is None and lm.size is None)
        if not root_relative:
            K = K if K is not None else assumed_intrinsics(lm.size)
            shift, ok = camera_translation(lm, K, valid)
            points, valid = lm.world + shift[:, None], valid & ok[:, None]
            provenance["intrinsics"] = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]}
        provenance["up_axis_camera"] = axes[2].tolist()
    else:  # user keypoints: taken as world coordinates, z up, metres
        axes = np.eye(3)
    pos, given = map_to_bodies(points @ axes.T, valid, lm.skeleton)
    pos, factor = floor_and_scale(pos, given, scale)
    times = np.arange(pos.shape[0]) / lm.fps
    provenance.update({"scale": factor, "root_translation": "none" if root_relative else "from image + intrinsics"})
    return keypoint_directive(pos, given, times, "video", Path(lm.source).stem, provenance, root_relative=root_relative)


@dataclass
class Camera:
    name: str
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray  # world → camera (OpenCV)
    t: np.ndarray

    @property
    def projection(self) -> np.ndarray:
        return self.K @ np.hstack((self.R, self.t[:, None]))


def read_qca(path: str | Path) -> list[Camera]:
    """The cameras of a Qualisys calibration file, in file order."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, FileNotFoundError, OSError) as exc:
        raise ValueError(f"{path}: not a readable Qualisys calibration ({exc})") from None
    cams = []
    for c in root.iter("camera"):
        try:
            t, i = c.find("transform").attrib, c.find("intrinsic").attrib
            stored = np.array([[float(t[f"r{a}{b}"]) for b in "123"] for a in "123"])
            centre = np.array([float(t[k]) for k in "xyz"]) / 1000.0
            s = 64.0  # Qualisys stores intrinsics in 1/64 pixel
            K = np.array([[float(i["focalLengthU"]) / s, 0, float(i["centerPointU"]) / s],
                          [0, float(i["focalLengthV"]) / s, float(i["centerPointV"]) / s], [0, 0, 1]])  # fmt: skip
            dist = np.array([float(i[k]) for k in ("radialDistortion1", "radialDistortion2", "tangentalDistortion1",
                                                   "tangentalDistortion2", "radialDistortion3")])  # fmt: skip
        except (AttributeError, KeyError, ValueError) as exc:
            raise ValueError(f"{path}: camera {c.attrib.get('serial')} lacks calibration fields ({exc})") from None
        world_to_camera = _CAMERA_FLIP @ stored  # stored by column: its transpose is camera → world
        cams.append(Camera(c.attrib.get("serial", f"cam{len(cams)}"), K, dist, world_to_camera,
                           -world_to_camera @ centre))  # fmt: skip
    if not cams:
        raise ValueError(f"{path}: no cameras")
    return cams


def triangulate(views: list[Landmarks], cameras: list[Camera], min_visibility: float = MIN_VISIBILITY):
    """Points (T, K, 3) in the calibration's world frame, valid (T, K), and per-point reprojection error (px)."""
    if len(views) != len(cameras):
        raise ValueError(f"{len(views)} views but {len(cameras)} calibrated cameras")
    counts = {v.image.shape[0] if v.image is not None else -1 for v in views}
    if -1 in counts:
        raise ValueError("multi-view needs image landmarks in every view")
    if len(counts) != 1:
        raise ValueError(f"the views have different frame counts: {[v.image.shape[0] for v in views]}")
    t, k = views[0].image.shape[:2]
    undistorted = [cv2.undistortPoints(v.image.reshape(-1, 1, 2), c.K, c.dist, P=c.K).reshape(t, k, 2)
                   for v, c in zip(views, cameras, strict=True)]  # fmt: skip
    P = np.stack([c.projection for c in cameras])
    seen = np.stack([v.visibility >= min_visibility for v in views])  # (V, T, K)
    points, valid, error = np.zeros((t, k, 3)), seen.sum(0) >= 2, np.full((t, k), np.nan)
    for f, j in zip(*np.nonzero(valid), strict=True):
        use = np.flatnonzero(seen[:, f, j])
        uv = np.stack([undistorted[v][f, j] for v in use])
        rows = np.concatenate([uv[:, :1] * P[use, 2] - P[use, 0], uv[:, 1:] * P[use, 2] - P[use, 1]])
        X = np.linalg.svd(rows)[2][-1]
        X = X[:3] / X[3]
        points[f, j] = X
        proj = P[use] @ np.append(X, 1.0)
        error[f, j] = np.linalg.norm(proj[:, :2] / proj[:, 2:] - uv, axis=1).mean()
    return points, valid, error


def multiview_directive(views: list[Landmarks], cameras: list[Camera], min_visibility: float = MIN_VISIBILITY,
                        scale: bool = True) -> tuple[Directive, dict]:  # fmt: skip
    """Global-keypoint directive of a calibrated multi-view capture (the calibration's world is z-up)."""
    points, valid, error = triangulate(views, cameras, min_visibility)
    pos, given = map_to_bodies(points, valid, views[0].skeleton)
    pos, factor = floor_and_scale(pos, given, scale)
    times = np.arange(pos.shape[0]) / views[0].fps
    stats = {"reprojection_px_median": float(np.nanmedian(error)), "reprojection_px_p90": float(np.nanpercentile(error, 90)),
             "triangulated_fraction": float(valid.mean())}  # fmt: skip
    provenance = {"sources": [v.source for v in views], "cameras": [c.name for c in cameras], "scale": factor, **stats}
    return keypoint_directive(pos, given, times, "video", Path(views[0].source).stem, provenance), stats


def run_mediapipe(video: str | Path) -> Landmarks:
    """MediaPipe Pose on every frame of a video (needs the `video` extra: pip install 'mhc[video]')."""
    video = Path(video)
    capture = cv2.VideoCapture(str(video))
    if not video.is_file() or not capture.isOpened():
        raise ValueError(f"{video}: OpenCV cannot open this video")
    fps = capture.get(cv2.CAP_PROP_FPS) or 30.0
    ok, frame = capture.read()
    if not ok:
        raise ValueError(f"{video}: the video has no frames")
    try:
        import mediapipe as mp
    except ImportError:
        raise ValueError(f"{video}: reading videos needs MediaPipe: pip install 'mhc[video]' (or pass MediaPipe "
                         f"outputs / keypoint arrays)") from None  # fmt: skip
    world, image, vis = [], [], []
    with mp.solutions.pose.Pose(static_image_mode=False, model_complexity=1, smooth_landmarks=True) as pose:
        while ok:
            result = pose.process(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
            h, w = frame.shape[:2]
            if result.pose_world_landmarks is None:
                world.append(np.zeros((33, 3)))
                image.append(np.zeros((33, 2)))
                vis.append(np.zeros(33))
            else:
                world.append([[p.x, p.y, p.z] for p in result.pose_world_landmarks.landmark])
                image.append([[p.x * w, p.y * h] for p in result.pose_landmarks.landmark])
                vis.append([p.visibility for p in result.pose_landmarks.landmark])
            ok, frame = capture.read()
    if not np.asarray(vis).any():
        raise ValueError(f"{video}: no person detected")
    return Landmarks(np.asarray(world, float), np.asarray(image, float), np.asarray(vis, float), float(fps), str(video),
                     size=(w, h))  # fmt: skip
