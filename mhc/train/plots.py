"""Learning-curve PNGs from a run's progress.csv (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

from mhc.figures import pyplot, save_figure
from mhc.train.amp import PART_NAMES
from mhc.train.logger import read_progress

# figure name → (title, [(column, label)])
FIGURES = {
    "reward": ("Reward terms per step", [("reward", "total"), ("mean_tracking", "tracking r_tr"), ("style", "style r_st"),
                                         ("mean_energy", "energy c")]),
    "tracking": ("Tracking cascade", [("mean_r_height", "r_h"), ("mean_r_orientation", "r_o"),
                                      ("mean_r_velocity", "r_v"), ("mean_r_joints", "r_l")]),
    "episodes": ("Episodes", [("episode_length", "length (steps)")]),
    "falls": ("Falls", [("fall_rate", "fall rate")]),
    "discriminator": ("Discriminators: mean D", [(f"D_{p}_{side}", f"{p} {side}") for p in PART_NAMES
                                                 for side in ("demo", "agent")]),
    "accuracy": ("Discriminator accuracy", [(f"acc_{p}", p) for p in PART_NAMES]),
    "speed": ("Samples per second", [("samples_per_second", "samples/s")]),
}  # fmt: skip


def plot_run(run_dir: str | Path, out: str | Path | None = None) -> list[Path]:
    """Write one PNG per figure (x = samples) into out (default run_dir/plots); returns the paths."""
    plt = pyplot()
    data = read_progress(run_dir)
    out = Path(out) if out else Path(run_dir) / "plots"
    out.mkdir(parents=True, exist_ok=True)
    x = data["samples"]
    paths = []
    for name, (title, series) in FIGURES.items():
        present = [(c, label) for c, label in series if c in data]
        if not present:
            continue
        fig, ax = plt.subplots(figsize=(7, 4))
        for column, label in present:
            ax.plot(x, data[column], label=label)
        ax.set(title=f"{title} — {Path(run_dir).name}", xlabel="samples")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        paths.append(save_figure(fig, out / f"{name}.png"))
    return paths
