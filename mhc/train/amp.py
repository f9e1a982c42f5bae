"""The AMP style term: five part discriminators on W-frame windows of pose features, their demonstrations,
replay buffer, loss and style reward.

A window is W consecutive frames of the env's pose features (mhc.env.observations.pose_features), flattened
(W · POSE_SIZE). Parts pick features by body (PARTS). By default one network scores all five parts: its input
is the window with the other parts' features zeroed, plus the part's one-hot code (the paper's implementation);
`separate=True` gives each part its own network over only its features.

Positives are windows of the dataset M (not M+); negatives are the controller's windows, fresh and replayed.
Loss: binary cross-entropy, a gradient penalty on the positives and a logit (last-layer weight) regulariser.
Style reward r_st = mean over parts of -log(1 - D_k), with 1 - D_k floored at 1e-4.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from mhc.env.observations import POSE_SIZE, pose_feature_indices, pose_features
from mhc.masks import UPPER_BODIES
from mhc.train.networks import mlp

_ARM = ("upper_arm", "lower_arm", "hand")
_LEGS = tuple(f"{side}_{b}" for side in ("right", "left") for b in ("thigh", "shin", "foot"))
PARTS: dict[str, list[int]] = {
    "upper_right": pose_feature_indices(("torso", "head", *(f"right_{b}" for b in _ARM)), root=False),
    "upper_left": pose_feature_indices(("torso", "head", *(f"left_{b}" for b in _ARM)), root=False),
    "root": pose_feature_indices(("pelvis",), root=True),
    "lower_body": pose_feature_indices(("pelvis", *_LEGS), root=True),
    "full_body": pose_feature_indices(("pelvis", *UPPER_BODIES, *_LEGS), root=True),
}
PART_NAMES = tuple(PARTS)


def _window_index(indices: list[int], window: int) -> torch.Tensor:
    """Indices of a part's features in a flattened window (W · POSE_SIZE)."""
    base = torch.tensor(indices)
    return (torch.arange(window)[:, None] * POSE_SIZE + base).flatten()


class PartDiscriminators(nn.Module):
    """D_k(window) logits for the five parts, shared (masked) or separate networks."""

    def __init__(self, window: int, hidden: list[int], separate: bool = False):
        super().__init__()
        self.window, self.separate = window, separate
        size = window * POSE_SIZE
        masks = torch.zeros(len(PARTS), size)
        for k, indices in enumerate(PARTS.values()):
            masks[k, _window_index(indices, window)] = 1.0
        self.register_buffer("part_masks", masks)
        for k, m in enumerate(masks):
            self.register_buffer(f"index_{k}", torch.nonzero(m).squeeze(1), persistent=False)
        if separate:
            self.nets = nn.ModuleList(mlp([int(m.sum()), *hidden], 1) for m in masks)
        else:
            self.nets = nn.ModuleList([mlp([size + len(PARTS), *hidden], 1)])
            self._groups(masks)

    def forward(self, windows: torch.Tensor) -> torch.Tensor:
        """Logits (B, K) for flattened windows (B, W · POSE_SIZE)."""
        if self.separate:
            return torch.cat([net(windows[:, getattr(self, f"index_{k}")]) for k, net in enumerate(self.nets)], -1)
        return self._shared(windows)

    def _shared(self, windows: torch.Tensor) -> torch.Tensor:
        """The shared network on each part's masked window and one-hot code, without the masking: zeroed features
        add nothing to the first layer, and every part is a union of disjoint feature groups (`_groups`), so the
        first layer multiplies each group once and each part sums its groups' products. The same function and
        gradients as masking the full window five times, for one full window's matmul."""
        net, size = self.nets[0], self.window * POSE_SIZE
        first = net[0]
        x, w = windows[:, self.group_order], first.weight[:, self.group_order]  # groups contiguous
        products = [F.linear(x[:, a:b], w[:, a:b]) for a, b in self.group_bounds]
        hidden = [sum(products[g] for g in groups) + first.bias + first.weight[:, size + k]
                  for k, groups in enumerate(self.part_groups)]  # fmt: skip
        return net[1:](torch.stack(hidden, 1)).squeeze(-1)

    def _groups(self, masks: torch.Tensor) -> None:
        """Split the window's features into disjoint groups by which parts hold them (e.g. the right arm: upper
        right and full body); record each group's column range and the groups of each part."""
        signature = {}
        for column in torch.nonzero(masks.any(0)).squeeze(1).tolist():
            signature.setdefault(tuple(masks[:, column].bool().tolist()), []).append(column)
        keys = list(signature)
        order = [c for key in keys for c in signature[key]]
        ends = torch.tensor([len(signature[key]) for key in keys]).cumsum(0).tolist()
        self.register_buffer("group_order", torch.tensor(order), persistent=False)
        self.group_bounds = list(zip([0, *ends[:-1]], ends, strict=True))
        self.part_groups = [[g for g, key in enumerate(keys) if key[k]] for k in range(masks.shape[0])]

    def masked_reference(self, windows: torch.Tensor) -> torch.Tensor:
        """The shared network's logits computed literally: full window, other parts zeroed, one-hot code appended
        (what _shared computes faster; kept as its test reference)."""
        b, k = windows.shape[0], len(PARTS)
        masked = windows[:, None, :] * self.part_masks  # (B, K, size)
        code = torch.eye(k, dtype=windows.dtype, device=windows.device).expand(b, k, k)
        return self.nets[0](torch.cat((masked, code), -1)).squeeze(-1)

    def last_layers(self) -> list[torch.Tensor]:
        return [net[-1].weight for net in self.nets]


def style_reward(logits: torch.Tensor) -> torch.Tensor:
    """r_st (B,) = mean_k -log(max(1 - D_k, 1e-4)) from logits (B, K)."""
    prob = torch.sigmoid(logits)
    return -torch.log((1.0 - prob).clamp_min(1e-4)).mean(-1)


def discriminator_loss(model: PartDiscriminators, positive: torch.Tensor, negative: torch.Tensor,
                       grad_penalty: float, logit_reg: float) -> tuple[torch.Tensor, dict]:  # fmt: skip
    """The AMP loss and per-part statistics (mean D and accuracy on each side)."""
    positive = positive.detach().requires_grad_(True)
    pos_logits, neg_logits = model(positive), model(negative.detach())
    bce = F.binary_cross_entropy_with_logits
    loss = 0.5 * (bce(pos_logits, torch.ones_like(pos_logits)) + bce(neg_logits, torch.zeros_like(neg_logits)))
    grad = torch.autograd.grad(pos_logits.sum(), positive, create_graph=True)[0]
    penalty = grad.pow(2).sum(-1).mean()
    reg = sum(w.pow(2).sum() for w in model.last_layers())
    total = loss + grad_penalty * penalty + logit_reg * reg
    with torch.no_grad():
        d_pos, d_neg = torch.sigmoid(pos_logits), torch.sigmoid(neg_logits)
        stats = {"disc_loss": float(loss), "disc_grad_penalty": float(penalty)}
        for k, name in enumerate(PART_NAMES):
            stats[f"D_{name}_demo"] = float(d_pos[:, k].mean())
            stats[f"D_{name}_agent"] = float(d_neg[:, k].mean())
            stats[f"acc_{name}"] = float(0.5 * ((d_pos[:, k] > 0.5).float().mean() + (d_neg[:, k] < 0.5).float().mean()))
    return total, stats


class DemoWindows:
    """Every W-frame window of the dataset's clips (positives), sampled by clip weight."""

    def __init__(self, dataset, window: int):
        feats, starts, weights = [], [], []
        offset = 0
        for motion, weight in zip(dataset.motions, dataset.weights, strict=True):
            f = pose_features(motion.frames.float())
            count = f.shape[0] - window + 1
            if count > 0:
                starts.append(torch.arange(count) + offset)
                weights.append(torch.full((count,), weight / count))
            feats.append(f)
            offset += f.shape[0]
        if not starts:
            raise ValueError(f"no clip has {window} frames for the discriminator windows")
        self.features = torch.cat(feats)
        self.starts, self.weights = torch.cat(starts), torch.cat(weights)
        self.window = window

    def sample(self, n: int, generator: torch.Generator) -> torch.Tensor:
        """n flattened windows (n, W · POSE_SIZE)."""
        pick = self.starts[torch.multinomial(self.weights, n, replacement=True, generator=generator)]
        return self.features[pick[:, None] + torch.arange(self.window)].flatten(1)


class PoseFrames:
    """The controller's pose features frame by frame in a ring, and each env's current window as frame numbers.

    Consecutive windows of an env share W - 1 frames, so each frame is kept once and a window is W frame numbers
    (non-decreasing: an episode's first window repeats its initial pose). Frame numbers count every frame ever
    written; frame k sits in slot k % capacity until capacity more frames are written. The replay then holds
    window numbers, not windows: with default.yaml its 50,000 windows need 78 MB of frames instead of 352 MB."""

    def __init__(self, capacity: int, num_envs: int, window: int):
        self.data = torch.zeros(capacity, POSE_SIZE)
        self.written = 0
        self.current = torch.zeros(num_envs, window, dtype=torch.long)

    def _write(self, pose: torch.Tensor) -> torch.Tensor:
        numbers = torch.arange(self.written, self.written + pose.shape[0])
        self.data[numbers % self.data.shape[0]] = pose
        self.written += pose.shape[0]
        return numbers

    def start(self, env_ids: torch.Tensor, pose: torch.Tensor) -> None:
        """New episodes: the window is the initial pose (len(env_ids), POSE_SIZE) repeated."""
        self.current[env_ids] = self._write(pose)[:, None]

    def push(self, pose: torch.Tensor) -> torch.Tensor:
        """Append every env's new frame (N, POSE_SIZE); returns the windows ending at it as frame numbers (N, W)."""
        self.current = torch.cat((self.current[:, 1:], self._write(pose)[:, None]), 1)
        return self.current

    def alive(self, numbers: torch.Tensor) -> torch.Tensor:
        """Whether each window's (..., W) frames are all still in the ring (its first frame is its oldest)."""
        return numbers[..., 0] >= self.written - self.data.shape[0]

    def windows(self, numbers: torch.Tensor) -> torch.Tensor:
        """The flattened windows (..., W · POSE_SIZE) of frame numbers (..., W)."""
        if not bool(self.alive(numbers).all()):
            raise RuntimeError(f"pose frames overwritten: a ring of {self.data.shape[0]} frames is too small")
        return self.data[numbers % self.data.shape[0]].flatten(-2)

    def state_dict(self) -> dict:
        kept = min(self.written, self.data.shape[0])
        return {"data": self.data[:kept].clone(), "written": self.written, "current": self.current.clone(),
                "capacity": self.data.shape[0]}  # fmt: skip

    def load_state_dict(self, state: dict) -> None:
        if state["capacity"] != self.data.shape[0] or state["current"].shape != self.current.shape:
            raise ValueError(f"pose frames for a ring of {state['capacity']} and windows {tuple(state['current'].shape)}, "
                             f"this config has {self.data.shape[0]} and {tuple(self.current.shape)}")  # fmt: skip
        self.data[: state["data"].shape[0]] = state["data"]
        self.written, self.current = int(state["written"]), state["current"].clone()


class ReplayBuffer:
    """A ring of the controller's past windows, kept as frame numbers into PoseFrames."""

    def __init__(self, capacity: int, window: int):
        self.numbers = torch.zeros(capacity, window, dtype=torch.long)
        self.count, self.next = 0, 0

    def add(self, numbers: torch.Tensor) -> None:
        numbers = numbers[-self.numbers.shape[0] :]
        n = numbers.shape[0]
        idx = (torch.arange(n) + self.next) % self.numbers.shape[0]
        self.numbers[idx] = numbers
        self.next = int((self.next + n) % self.numbers.shape[0])
        self.count = min(self.count + n, self.numbers.shape[0])

    def sample(self, n: int, generator: torch.Generator, frames: PoseFrames) -> torch.Tensor | None:
        """n windows (n, W · POSE_SIZE) drawn from those whose frames are still in the ring; None if there are none."""
        live = torch.nonzero(frames.alive(self.numbers[: self.count])).squeeze(1)
        if live.numel() == 0:
            return None
        return frames.windows(self.numbers[live[torch.randint(0, live.numel(), (n,), generator=generator)]])

    def state_dict(self) -> dict:
        return {"numbers": self.numbers[: self.count].clone(), "next": self.next, "capacity": self.numbers.shape[0]}

    def load_state_dict(self, state: dict) -> None:
        if state["capacity"] != self.numbers.shape[0]:
            raise ValueError(f"replay buffer of {state['capacity']} windows, this config has {self.numbers.shape[0]}")
        self.count = state["numbers"].shape[0]
        self.numbers[: self.count] = state["numbers"]
        self.next = int(state["next"])
