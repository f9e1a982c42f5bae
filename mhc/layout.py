"""The one channel layout of a motion frame: names → slices of the flat feature vector (F = 347 values).

Every other module indexes frames through `LAYOUT` by name (`LAYOUT.view(x, "global_pos")`,
`LAYOUT.indices("global_pos", bodies=["head"])`); no index number appears anywhere else.

| channel      | shape   | group      | meaning                                                                   |
|--------------|---------|------------|---------------------------------------------------------------------------|
| root_pos     | (3,)    | root       | pelvis position, world, m                                                 |
| root_quat    | (4,)    | root       | pelvis orientation, world, xyzw                                           |
| root_rot6d   | (6,)    | root       | the same orientation as 6D                                                |
| root_lin_vel | (3,)    | root       | pelvis linear velocity, world, m/s                                        |
| root_ang_vel | (3,)    | root       | pelvis angular velocity, world, rad/s                                     |
| root_heading | (2,)    | root       | (cos, sin) of the pelvis heading (yaw of its x axis)                      |
| dof_pos      | (28,)   | dof        | ball joint: rotation vector of its local rotation; hinge: angle about +y   |
| dof_vel      | (28,)   | dof        | ball joint: angular velocity in the child frame (PyBullet's); hinge: rad/s |
| joint_rot6d  | (15, 6) | joint_rot  | per body: rotation relative to its parent (pelvis: relative to heading)   |
| local_pos    | (15, 3) | local_pos  | body positions minus root position, in the root's heading (yaw) frame     |
| global_pos   | (15, 3) | global_pos | body positions, world, m                                                  |
| global_rot6d | (15, 6) | global_rot | body orientations, world, 6D                                              |

The groups are the paper's four channels (root, joint rotations, local positions, global positions), the DoF
state the simulator needs, and world orientations (what a VR headset and controllers give).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import prod

import torch

from mhc.humanoid import spec


@dataclass(frozen=True)
class Channel:
    """One named block of the frame vector: values [start, start + size) reshaped to `shape`."""

    name: str
    shape: tuple[int, ...]
    group: str
    start: int

    @property
    def size(self) -> int:
        """Number of scalars in the channel."""
        return prod(self.shape)

    @property
    def slice(self) -> slice:
        """Slice of the flat frame vector."""
        return slice(self.start, self.start + self.size)

    @property
    def per_body(self) -> bool:
        """Whether the first axis of the shape is the body axis."""
        return len(self.shape) == 2 and self.shape[0] == spec.NUM_BODIES


_CHANNEL_SPECS: tuple[tuple[str, tuple[int, ...], str], ...] = (
    ("root_pos", (3,), "root"),
    ("root_quat", (4,), "root"),
    ("root_rot6d", (6,), "root"),
    ("root_lin_vel", (3,), "root"),
    ("root_ang_vel", (3,), "root"),
    ("root_heading", (2,), "root"),
    ("dof_pos", (spec.NUM_DOFS,), "dof"),
    ("dof_vel", (spec.NUM_DOFS,), "dof"),
    ("joint_rot6d", (spec.NUM_BODIES, 6), "joint_rot"),
    ("local_pos", (spec.NUM_BODIES, 3), "local_pos"),
    ("global_pos", (spec.NUM_BODIES, 3), "global_pos"),
    ("global_rot6d", (spec.NUM_BODIES, 6), "global_rot"),
)


class Layout:
    """Names → slices of the flat frame vector, with per-body sub-slices of the per-body channels."""

    def __init__(self, channel_specs=_CHANNEL_SPECS):
        self.channels: dict[str, Channel] = {}
        start = 0
        for name, shape, group in channel_specs:
            self.channels[name] = Channel(name, shape, group, start)
            start += self.channels[name].size
        self.size = start

    @property
    def names(self) -> tuple[str, ...]:
        """Channel names in layout order."""
        return tuple(self.channels)

    @property
    def groups(self) -> dict[str, tuple[str, ...]]:
        """Group name → its channel names."""
        out: dict[str, list[str]] = {}
        for c in self.channels.values():
            out.setdefault(c.group, []).append(c.name)
        return {k: tuple(v) for k, v in out.items()}

    def channel(self, name: str) -> Channel:
        """The channel called `name`; the error lists the valid names."""
        if name not in self.channels:
            raise ValueError(f"unknown channel {name!r}; valid channels: {', '.join(self.channels)}")
        return self.channels[name]

    def view(self, frames: torch.Tensor, name: str) -> torch.Tensor:
        """The channel of frames (..., F) as (..., *shape); a view, so writes go through."""
        c = self.channel(name)
        return frames[..., c.slice].unflatten(-1, c.shape)

    def indices(
        self, name: str, bodies: list[str] | tuple[str, ...] | None = None, components: list[int] | None = None
    ) -> list[int]:
        """Flat indices of a channel; of the named bodies' entries of a per-body channel; or of some components
        of a flat channel (e.g. root_pos component 2, the height)."""
        c = self.channel(name)
        if components is not None:
            if c.per_body or any(not 0 <= k < c.size for k in components):
                raise ValueError(f"components {components} do not fit channel {name!r} of shape {c.shape}")
            return [c.start + k for k in components]
        if bodies is None:
            return list(range(c.start, c.start + c.size))
        if not c.per_body:
            raise ValueError(f"channel {name!r} is not per body; per-body channels: {self.per_body_channels}")
        width = c.shape[1]
        out: list[int] = []
        for body in bodies:
            b = spec.body_index(body)
            out += list(range(c.start + b * width, c.start + (b + 1) * width))
        return out

    @property
    def per_body_channels(self) -> tuple[str, ...]:
        """Names of the channels laid out per body."""
        return tuple(n for n, c in self.channels.items() if c.per_body)

    def pack(self, values: dict[str, torch.Tensor]) -> torch.Tensor:
        """Frames (..., F) from a dict holding every channel as (..., *shape)."""
        missing = set(self.channels) - set(values)
        if missing:
            raise ValueError(f"missing channels: {sorted(missing)}")
        parts = [values[n].flatten(-len(c.shape)) for n, c in self.channels.items()]
        return torch.cat(parts, dim=-1)

    def describe(self) -> list[dict]:
        """The layout as plain data (stored in files so readers need no mhc)."""
        return [
            {"name": c.name, "shape": list(c.shape), "group": c.group, "start": c.start} for c in self.channels.values()
        ]


LAYOUT = Layout()
