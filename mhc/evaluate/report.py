"""Evaluate policies on protocol cases and write the report: JSON (every number), Markdown (Table-1 layout),
PNG masking plots (MPJPE and success per channel mask and per joint-masking percentage)."""

from __future__ import annotations

import json
import os
from collections import defaultdict
from pathlib import Path

import torch

from mhc.episodes import EpisodeBatch
from mhc.evaluate.harness import record
from mhc.evaluate.metrics import RULES, clip_metrics, summarise
from mhc.evaluate.protocols import CATCHUP_FAILED, CHANNEL_MASKS, JOINT_PERCENTS, PROTOCOLS
from mhc.figures import pyplot, save_figure
from mhc.sim.world import PhysicsConfig


def _batches(cases: list) -> dict[int, list[int]]:
    """Case indices grouped by episode length (one env batch each)."""
    groups: dict[int, list[int]] = defaultdict(list)
    for i, case in enumerate(cases):
        groups[case.episode.directive.shape[1]].append(i)
    return groups


def _stack(episodes: list[EpisodeBatch]) -> EpisodeBatch:
    return EpisodeBatch(*(torch.cat([getattr(e, f) for e in episodes]) for f in
                          ("init", "directive", "mask", "preset", "fallen")))  # fmt: skip


def run_cases(policy, cases: list, horizon: int, workers: int = 1, batch: int = 32, progress=None,
              physics: PhysicsConfig | None = None) -> list[dict]:  # fmt: skip
    """Per-case results (metrics dicts with protocol, setting, clip), in the order of cases; every policy of one
    report runs in the controller's physics."""
    results: list[dict | None] = [None] * len(cases)
    for _, indices in sorted(_batches(cases).items()):
        for start in range(0, len(indices), batch):
            chunk = indices[start : start + batch]
            recordings = record(policy, _stack([cases[i].episode for i in chunk]), horizon, workers, progress, physics)
            for i, rec in zip(chunk, recordings, strict=True):
                case = cases[i]
                m = clip_metrics(rec.sim, rec.ref, rec.mask, case.skip)
                if case.protocol == "catchup":  # looser rule: fewer than 25 % failed frames
                    m.success["paper"] = m.failed_fraction < CATCHUP_FAILED
                    m.success["floor"] = m.failed_fraction * m.frames < max(CATCHUP_FAILED * m.frames, 10)
                results[i] = {"protocol": case.protocol, "setting": case.setting, "clip": case.clip,
                              "blew_up": rec.blew_up, **m.as_dict()}  # fmt: skip
    return results


def _clip_objects(rows: list[dict]):
    from mhc.evaluate.metrics import ClipMetrics

    return [ClipMetrics(r["mpjpe_mm"], r["global_mpjpe_mm"], r["failed_fraction"], r["frames"], r["success"])
            for r in rows]  # fmt: skip


def summarise_results(results: dict[str, list[dict]], rule: str = "paper") -> dict:
    """policy → protocol → summary, plus protocol → setting → summary for the masking figure."""
    out = {}
    for policy, rows in results.items():
        by_protocol: dict = {}
        for protocol in PROTOCOLS:
            sel = [r for r in rows if r["protocol"] == protocol]
            if not sel:
                continue
            settings = {s: summarise(_clip_objects([r for r in sel if r["setting"] == s]), rule)
                        for s in dict.fromkeys(r["setting"] for r in sel)}  # fmt: skip
            by_protocol[protocol] = {**summarise(_clip_objects(sel), rule), "settings": settings}
        out[policy] = by_protocol
    return out


def markdown_table(summary: dict, dataset: str) -> str:
    """The paper's Table 1 layout: one row per policy, MPJPE (mm) and success per protocol."""
    protocols = [p for p in PROTOCOLS if any(p in s for s in summary.values())]
    head = "| policy | " + " | ".join(f"{p} MPJPE (mm) | {p} success" for p in protocols) + " |"
    rule = "|---|" + "---|---|" * len(protocols)
    note = (f"Dataset: {dataset}. Success rule: paper (fewer than 10 % failed frames; catch-up 25 %, after its "
            "transition window).")
    lines = [note, "", head, rule]
    for policy, by_protocol in summary.items():
        cells = []
        for p in protocols:
            s = by_protocol.get(p)
            cells += [f"{s['mpjpe_mm']:.1f}", f"{100 * s['success']:.1f} %"] if s else ["–", "–"]
        lines.append(f"| {policy} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_report(out_dir: str | Path, results: dict, summary: dict, dataset: str, meta: dict) -> list[Path]:
    """report.json, report.md and the masking plots (when `complete` ran)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    payload = {"dataset": dataset, **meta, "success_rules": list(RULES), "summary": summary, "clips": results}
    _atomic_write(out / "report.json", json.dumps(payload, indent=2))
    _atomic_write(out / "report.md", markdown_table(summary, dataset))
    paths = [out / "report.json", out / "report.md"]
    if any("complete" in s for s in summary.values()):
        paths += _masking_plots(out, summary)
    return paths


def _masking_plots(out: Path, summary: dict) -> list[Path]:
    plt = pyplot()
    groups = {"channel_masks": list(CHANNEL_MASKS),
              "joint_masking": ["keypoints"] + [f"keypoints_{p}%" for p in JOINT_PERCENTS[1:]]}  # fmt: skip
    paths = []
    for name, settings in groups.items():
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        labels = settings if name == "channel_masks" else [f"{p} %" for p in JOINT_PERCENTS]
        for policy, by_protocol in summary.items():
            s = by_protocol.get("complete", {}).get("settings", {})
            axes[0].plot(labels, [s.get(k, {}).get("mpjpe_mm", float("nan")) for k in settings], "o-", label=policy)
            axes[1].plot(labels, [100 * s.get(k, {}).get("success", float("nan")) for k in settings], "o-", label=policy)
        axes[0].set(title="MPJPE (mm), selected joints", xlabel="mask" if name == "channel_masks" else "joints hidden")
        axes[1].set(title="success (%)", xlabel=axes[0].get_xlabel(), ylim=(-5, 105))
        for ax in axes:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        paths.append(save_figure(fig, out / f"{name}.png"))
    return paths
