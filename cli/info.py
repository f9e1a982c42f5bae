"""Describe the humanoid, the frame layout, or a prepared dataset. Never fails on a good install.

examples:
  mhc info                      # humanoid, DoF, layout, model paths, how PyBullet is called
  mhc info out/deepmimic.npz    # clips of a dataset
  mhc info --json
"""

from __future__ import annotations

from cli.common import EXIT_OK, add_json_flag, add_stage_parser, fail, print_json
from mhc.dataset import load_dataset
from mhc.humanoid import spec
from mhc.humanoid.urdf import kinematic_urdf_path, sim_urdf_path
from mhc.layout import LAYOUT
from mhc.sim import bullet_api


def add_parser(subparsers) -> None:
    """Register `mhc info`."""
    parser = add_stage_parser(subparsers, "info", "describe the humanoid, layout or a dataset", __doc__)
    parser.add_argument("dataset", nargs="?", help="a prepared dataset (.npz)")
    add_json_flag(parser)
    parser.set_defaults(run=run)


def run(args) -> int:
    """Print the description."""
    if args.dataset:
        try:
            dataset = load_dataset(args.dataset)
        except ValueError as exc:
            return fail(str(exc))
        clips = [{"name": m.name, "frames": m.num_frames, "seconds": round(m.duration, 2), "loop": m.loop,
                  "weight": w, "source": m.source} for m, w in zip(dataset.motions, dataset.weights)]  # fmt: skip
        info = {"dataset": args.dataset, "fps": dataset.fps, "clips": clips}
    else:
        info = {
            "bodies": list(spec.BODY_NAMES), "dofs": list(spec.dof_names()), "mass_kg": round(spec.total_mass(), 2),
            "layout": LAYOUT.describe(), "frame_size": LAYOUT.size,
            "kinematic_urdf": str(kinematic_urdf_path()), "sim_urdf": str(sim_urdf_path()),
            "bullet_calls": "c_api" if bullet_api.reachable() else "python",
        }  # fmt: skip
    if args.json:
        print_json(info)
    elif args.dataset:
        for c in info["clips"]:
            print(
                f"{c['name']:<40} {c['frames']:>6} frames {c['seconds']:>7.2f} s  loop={c['loop']}  weight={c['weight']}"
            )
    else:
        print(f"humanoid: {len(spec.BODY_NAMES)} bodies, {spec.NUM_DOFS} DoF, {info['mass_kg']} kg")
        print(
            f"frame layout ({LAYOUT.size} values): "
            + ", ".join(f"{c['name']}{tuple(c['shape'])}" for c in info["layout"])
        )
        print(f"kinematic URDF: {info['kinematic_urdf']}\nsimulation URDF: {info['sim_urdf']}")
        calls = {"c_api": "its C API, from compiled loops (mhc.sim.bullet_api)",
                 "python": f"its Python functions (the C API is not reachable here, or {bullet_api.CALLS_VARIABLE}"
                           f"=python)"}[info["bullet_calls"]]  # fmt: skip
        print(f"PyBullet is called through {calls}")
    return EXIT_OK
