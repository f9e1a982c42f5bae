"""Video → keypoint directives. Inputs: videos (MediaPipe, with the `video` extra), MediaPipe outputs (.npz) or
keypoint arrays (.npy/.npz (T, J, 3) with --joint-map). Each input is one monocular capture: global positions, the root
translation recovered from the image landmarks and the camera intrinsics (--camera of a --calibration, else an
assumed --fov); --no-root-translation gives root-relative positions instead. With --calibration and several
inputs, they are the synchronised views of one capture, in the calibration's camera order, triangulated into
global positions (the reprojection error is reported).
Occluded or low-visibility joints are masked per frame.

examples:
  mhc track-video ../shared/data/video/mediapipe/mediapipe_pose_sports2d_demo.npz -o out/video/
  mhc track-video cam01.npz --calibration Calib.qca.txt --camera cam01 -o out/cam01.npz   # known intrinsics
  mhc track-video ../shared/data/video/mediapipe/mediapipe_pose_pose2sim_singleperson_cam0{1,2,3,4}.npz \\
      --calibration ../shared/data/video/pose2sim_singleperson_Calib.qca.txt -o out/p2s.npz --json
  mhc track-video my_keypoints.npy --joint-map coco17 --fps 25 -o out/mine.npz
  mhc track-video videos/*.mp4 -o out/video/          # needs: pip install 'mhc[video]'
"""

from __future__ import annotations

from pathlib import Path

from cli.common import add_json_flag, add_stage_parser, fail, write_directives_batch
from mhc.convert.keypoints import JOINT_COUNTS
from mhc.convert.video import (ASSUMED_FOV, MIN_VISIBILITY, assumed_intrinsics, monocular_directive,
                               multiview_directive, read_landmarks, read_qca, run_mediapipe)  # fmt: skip

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")


def add_parser(subparsers) -> None:
    """Register `mhc track-video`."""
    parser = add_stage_parser(subparsers, "track-video", "videos or keypoints → keypoint directives", __doc__)
    parser.add_argument("inputs", nargs="+", help="videos, MediaPipe .npz outputs or keypoint arrays")
    parser.add_argument("--calibration", help="Qualisys .qca.txt: several inputs are the views of one capture")
    parser.add_argument("--camera", help="monocular: the calibration's camera (serial) that filmed the input")
    parser.add_argument("--fov", type=float, default=ASSUMED_FOV, help="monocular, no calibration: assumed field of "
                        "view across the longer image side, degrees (default 60)")  # fmt: skip
    parser.add_argument("--no-root-translation", action="store_true", help="monocular: root-relative positions")
    parser.add_argument("--joint-map", choices=sorted(JOINT_COUNTS), help="joint map of plain keypoint arrays")
    parser.add_argument("--fps", type=float, help="frame rate of plain keypoint arrays (default 30)")
    parser.add_argument("--min-visibility", type=float, default=MIN_VISIBILITY)
    parser.add_argument("--no-scale", action="store_true", help="keep the person's size (default: our leg length)")
    parser.add_argument("-o", "--out", required=True, help="output .npz (one directive) or folder")
    add_json_flag(parser)
    parser.set_defaults(run=run)


def _landmarks(path: str, args):
    if Path(path).suffix.lower() in VIDEO_SUFFIXES:
        return run_mediapipe(path)
    return read_landmarks(path, args.joint_map, args.fps)


def _monocular(path: str, args, scale: bool) -> list:
    lm = _landmarks(path, args)
    K = None
    if args.camera:
        cameras = {c.name: c for c in read_qca(args.calibration)}
        if args.camera not in cameras:
            raise ValueError(f"{args.calibration}: no camera {args.camera!r}; cameras: {', '.join(cameras)}")
        K = cameras[args.camera].K
    elif lm.size is not None:
        K = assumed_intrinsics(lm.size, args.fov)
    return [monocular_directive(lm, args.min_visibility, scale, K, not args.no_root_translation)]


def run(args) -> int:
    scale = not args.no_scale
    if args.camera and not args.calibration:
        return fail("--camera needs --calibration")
    if args.calibration and not args.camera:
        def capture():
            cameras = read_qca(args.calibration)
            views = [_landmarks(p, args) for p in args.inputs]
            directive, _ = multiview_directive(views, cameras, args.min_visibility, scale)
            return [directive]

        if len(args.inputs) < 2:
            return fail("--calibration needs two or more views")
        return write_directives_batch([(args.inputs[0], capture)], args.out, args.json, unit="capture")
    jobs = [(p, lambda p=p: _monocular(p, args, scale)) for p in args.inputs]
    return write_directives_batch(jobs, args.out, args.json)
