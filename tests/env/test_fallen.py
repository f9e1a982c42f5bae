"""The fallen-pose bank: every kept state is lying, at rest and not in the ground, checked in PyBullet itself."""

from __future__ import annotations

import numpy as np
import pybullet as p

from mhc.env.fallen import build_fallen_bank
from mhc.episodes import load_fallen_bank, save_fallen_bank
from mhc.layout import LAYOUT
from mhc.sim.world import BulletWorld, state_from_frames


def test_bank_states_rest_and_do_not_penetrate(deepmimic_dataset, tmp_path):
    frames, drops = build_fallen_bank(deepmimic_dataset, 8, seed=1, batch=16)
    save_fallen_bank(tmp_path / "fallen.npz", frames)
    bank = load_fallen_bank(tmp_path / "fallen.npz")
    assert bank.shape == (8, LAYOUT.size) and drops >= 8
    assert (LAYOUT.view(bank, "root_pos")[:, 2] < 0.5).all()
    world = BulletWorld(len(bank))
    try:
        state = state_from_frames(bank)
        for i in range(len(bank)):
            world.reset(i, state, i)
        p.performCollisionDetection(physicsClientId=world.client)
        depth = [
            c[8] for h in world.humanoids for c in p.getContactPoints(h.id, world.plane, physicsClientId=world.client)
        ]
        assert min(depth, default=0.0) > -0.015  # PyBullet's own contact distance: no body sunk in the ground
        before = world.read_state().root_pos.copy()
        for _ in range(15):  # half a second, limp
            world.step(None)
        moved = np.linalg.norm(world.read_state().root_pos - before, axis=1)
    finally:
        world.close()
    assert moved.max() < 0.03
