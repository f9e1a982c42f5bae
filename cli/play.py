"""Run a controller on directive files and render what it does: an MP4 of the simulated humanoid with the
directive's selected bodies as a green ghost and a time/error overlay (headless: TinyRenderer + OpenCV), and
the generated motion as a dataset file (<out>_motion.npz) that `mhc show` and `mhc info` read.

examples:
  mhc directive out/deepmimic.npz --clip humanoid3d_walk --mask keypoints -o out/walk_kp.npz
  mhc play out/smoke/checkpoint.pt out/walk_kp.npz -o out/walk_kp.mp4
  mhc play out/run1 out/directives/*.npz -o out/videos/ --json      # one video per directive
"""

from __future__ import annotations

from pathlib import Path

from cli.common import add_json_flag, add_stage_parser, fail, note_first_compile, report_batch, run_each


def add_parser(subparsers) -> None:
    """Register `mhc play`."""
    parser = add_stage_parser(subparsers, "play", "run a controller on directives and render MP4s", __doc__)
    parser.add_argument("checkpoint", help="checkpoint.pt or a run folder")
    parser.add_argument("directives", nargs="+", help="directive files (.npz, from `mhc directive` or a converter)")
    parser.add_argument("-o", "--out", required=True, help="output .mp4, or a folder for several directives")
    parser.add_argument("--size", default="640x480", help="WIDTHxHEIGHT")
    add_json_flag(parser)
    parser.set_defaults(run=run)


def _play_one(policy, path: str, out: Path, size: tuple[int, int]) -> dict:
    from mhc.dataset import Dataset, save_dataset
    from mhc.directive import load_directive
    from mhc.evaluate.harness import record
    from mhc.evaluate.metrics import clip_metrics
    from mhc.evaluate.playback import directive_episode, render_playback
    from mhc.motion import Motion

    directive = load_directive(path)
    if directive.num_frames < 2:
        raise ValueError(f"{path}: a directive needs at least 2 frames to play")
    rec = record(policy, directive_episode(directive), policy.horizon, physics=policy.physics)[0]
    name = directive.name or Path(path).stem
    render_playback(rec.sim, rec.ref, rec.mask, out, directive.fps, name, *size)
    motion = Motion(rec.sim, directive.fps, name=f"{name}_played", source=str(path))
    motion_path = out.with_name(f"{out.stem}_motion.npz")  # beside the video, never over the directive
    save_dataset(motion_path, Dataset([motion], [1.0]))
    metrics = clip_metrics(rec.sim, rec.ref, rec.mask, complete_reference=False)
    return {"directive": path, "video": str(out), "motion": str(motion_path), **metrics.as_dict()}


def run(args) -> int:
    from mhc.evaluate.harness import ControllerPolicy

    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
        policy = ControllerPolicy.from_checkpoint(args.checkpoint)
    except (ValueError, OSError) as exc:
        return fail(str(exc))
    out = Path(args.out)
    if len(args.directives) > 1 and out.suffix:
        return fail(f"{out}: several directives need a folder for -o, not a file")
    note_first_compile()  # the env's loops are imported with ControllerPolicy's module

    def play(path: str) -> dict:
        return _play_one(policy, path, out if out.suffix else out / f"{Path(path).stem}.mp4", (width, height))

    done, errors = run_each([(p, p) for p in args.directives], play, "playing", "directive",
                            catch=(ValueError, OSError, RuntimeError))  # fmt: skip
    played = [result for _, result in done]
    lines = lambda rows: (f"{r['directive']}: {r['video']} ({r['frames']} frames, MPJPE {r['mpjpe_mm']:.0f} mm), "
                          f"motion {r['motion']}" for r in rows)  # fmt: skip
    return report_batch("played", played, errors, args.json, lines)
