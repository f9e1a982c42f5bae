"""PyBullet's C API reached from numba (mhc.sim.bullet_api): the same numbers as PyBullet's Python calls."""

from __future__ import annotations

import sys
from dataclasses import fields

import numpy as np
import pybullet as p
import pytest

from mhc.humanoid import spec
from mhc.kinematics import dof_slots
from mhc.sim import bullet_api
from mhc.sim.world import BulletWorld, PhysicsConfig, SimState, empty_state

linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the client table is found in ELF files")


def _random_targets(world: BulletWorld, rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=(len(world.humanoids), spec.NUM_BODIES, 4))
    return world.flat_targets(q / np.linalg.norm(q, axis=-1, keepdims=True))


def _started(n: int, c_api: bool, config: PhysicsConfig | None = None) -> BulletWorld:
    world = BulletWorld(n, config or PhysicsConfig(), c_api=c_api)
    state = empty_state(n)
    state.root_pos[:, 2] = 0.95
    state.root_lin_vel[:, 0] = np.linspace(-1.0, 1.0, n)  # every humanoid moves differently
    for i in range(n):
        world.reset(i, state, i)
    return world


@linux
def test_the_client_table_is_found_on_this_platform():
    """pybullet's Linux wheel keeps its symbol table: the C API is reached, so the tests below compare two paths."""
    world = BulletWorld(1)
    try:
        assert world._calls is not None
    finally:
        world.close()
    assert world._calls is None  # the handle is dropped with its client


@linux
def test_the_world_checks_the_c_api_against_pybullets_calls_when_it_is_built():
    """BulletWorld keeps the C API only where its read of a humanoid equals PyBullet's: the check fails on a
    layout it does not match (here the joints' places in q reversed), so it can catch one."""
    world = BulletWorld(1)
    try:
        assert world._c_api_agrees()
        world._q_cols = world._q_cols[::-1].copy()
        assert not world._c_api_agrees()
    finally:
        world.close()


@linux
def test_contact_records_are_measured_where_pybullets_calls_agree_and_the_world_reads_them():
    """The contact record layout is found (the size this pybullet's records have), and a world whose humanoids
    lie on the ground gets the same contacts both ways, per humanoid and body, with none for a humanoid lifted
    clear of it."""
    size, _ = bullet_api._contact_records()
    assert size in bullet_api._RECORD_SIZES
    worlds = [_started(4, c_api=c_api) for c_api in (True, False)]
    try:
        for world in worlds:
            for _ in range(30):
                world.step(None)  # limp: they fall
            state = world.read_state()
            state.root_pos[2, 2] += 1.0  # lifted: no contact
            world.reset(2, state, 2)
            world.step(None)  # contacts are PyBullet's of its last step
        ours, theirs = (world.ground_contacts() for world in worlds)
        assert ours.sum() >= 6 and not ours[2].any()
        np.testing.assert_array_equal(ours, theirs)
    finally:
        for world in worlds:
            world.close()


@linux
def test_reads_through_the_c_api_equal_pybullets_calls_for_each_of_two_clients():
    """Two clients with different humanoid counts: each one's handle reads its own humanoids, bit for bit what
    getBasePositionAndOrientation, getBaseVelocity and getJointStatesMultiDof give (a wrong table slot would read
    the other client's humanoids, or none)."""
    worlds = [_started(n, c_api=True) for n in (2, 5)]
    try:
        rng = np.random.default_rng(3)
        for world in worlds:
            for _ in range(5):
                world.step_flat(_random_targets(world, rng))
        for world in worlds:
            rows = np.arange(len(world.humanoids))[::-1].copy()  # any order of rows
            ours = world._read_raw(rows)
            calls, world._calls = world._calls, None
            theirs = world._read_raw(rows)
            world._calls = calls
            for a, b in zip(ours, theirs, strict=True):
                assert np.abs(b).max() > 0.0
                np.testing.assert_array_equal(a, b)
    finally:
        for world in worlds:
            world.close()


@linux
@pytest.mark.parametrize("solver", ["batched", "bullet"])
def test_a_world_steps_through_the_c_api_as_through_pybullets_calls(solver):
    """Random PD targets for 40 control steps (falls and ground contact included): the same states bit for bit,
    and under the batched stable PD the same applied torques (their |tau|_1 to rounding), whether reads, torque
    sends and steps go through the C API (the batched stable PD's substeps: one compiled call) or PyBullet's
    Python calls."""
    config = PhysicsConfig(stable_pd_solver=solver)
    ours, theirs = _started(3, c_api=True, config=config), _started(3, c_api=False, config=config)
    try:
        assert ours._calls is not None and theirs._calls is None
        rng = np.random.default_rng(7)
        for _ in range(40):
            targets = _random_targets(ours, rng)
            ours.step_flat(targets)
            theirs.step_flat(targets)
        a, b = ours.read_state(), theirs.read_state()
        assert np.abs(a.root_lin_vel).max() > 0.1
        for field in fields(a):
            np.testing.assert_array_equal(getattr(a, field.name), getattr(b, field.name), err_msg=field.name)
        np.testing.assert_allclose(ours.torque_l1, theirs.torque_l1, rtol=1e-14)  # summed in another order
        contacts = ours.ground_contacts()
        assert contacts[:, 1:].any() and ours._calls.contacts is not None  # fallen: bodies other than the pelvis touch
        np.testing.assert_array_equal(contacts, theirs.ground_contacts())
    finally:
        ours.close()
        theirs.close()


@linux
def test_the_fused_step_and_read_gives_what_pybullets_calls_give_after_every_step():
    """step_and_read (the substeps, the state read and the contacts in one compiled call) against a world of
    PyBullet's Python calls stepped and read apart: the same states and contacts bit for bit after each of 40
    control steps (falls included), the same |tau|_1 to rounding; and a world with no C API says it cannot."""
    ours, theirs = _started(3, c_api=True), _started(3, c_api=False)
    try:
        assert not theirs.step_and_read(np.zeros((3, 36)), empty_state(3), np.zeros((3, spec.NUM_BODIES), bool))
        rng = np.random.default_rng(11)
        state, contacts, touched = empty_state(3), np.ones((3, spec.NUM_BODIES), dtype=bool), False
        for _ in range(40):
            targets = _random_targets(ours, rng)
            assert ours.step_and_read(targets, state, contacts)
            theirs.step_flat(targets)
            expected = theirs.read_state()
            for field in fields(state):
                np.testing.assert_array_equal(getattr(state, field.name), getattr(expected, field.name),
                                              err_msg=field.name)  # fmt: skip
            np.testing.assert_array_equal(contacts, theirs.ground_contacts())
            np.testing.assert_allclose(ours.torque_l1, theirs.torque_l1, rtol=1e-14)
            touched = touched or bool(contacts[:, 1:].any())
        assert touched and np.abs(state.root_lin_vel).max() > 0.1  # fallen: the test saw motion and contacts
    finally:
        ours.close()
        theirs.close()


def _random_state(n: int, rng: np.random.Generator) -> SimState:
    """States of n humanoids with every field in play: a turned, moving base, random joint rotations (the hinges'
    twist about +y, as the world's humanoid has them) and DoF velocities."""
    state = empty_state(n)
    state.root_pos[:] = rng.uniform(-0.5, 0.5, (n, 3)) + [0.0, 0.0, 1.2]
    quat = rng.normal(size=(n, 4))
    state.root_quat[:] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    state.root_lin_vel[:], state.root_ang_vel[:] = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    joints = rng.normal(size=(n, spec.NUM_BODIES, 4))
    state.joint_quat[:] = joints / np.linalg.norm(joints, axis=-1, keepdims=True)
    for body, kind, _ in dof_slots():
        if kind == "hinge":
            angle = rng.uniform(-1.0, 1.0, n)
            state.joint_quat[:, body] = np.stack([0 * angle, np.sin(angle / 2), 0 * angle, np.cos(angle / 2)], 1)
    state.dof_vel[:] = rng.normal(size=(n, spec.NUM_DOFS))
    return state


@linux
def test_resets_through_the_c_api_put_pybullet_where_its_python_calls_do():
    """Mid-run resets of some humanoids (in another order than their rows) to random states: PyBullet's own reads
    of every humanoid, then 10 steps on, equal bit for bit whether the resets went through the C API's pose
    commands or resetBasePositionAndOrientation, resetBaseVelocity and resetJointStatesMultiDof."""
    ours, theirs = _started(4, c_api=True), _started(4, c_api=False)
    try:
        rng = np.random.default_rng(5)
        for _ in range(5):
            targets = _random_targets(ours, rng)
            ours.step_flat(targets)
            theirs.step_flat(targets)
        state, indices, rows = _random_state(3, rng), [3, 0, 2], [1, 2, 0]
        for world in (ours, theirs):
            world.reset_many(indices, state, rows)
        for step in range(11):
            if step:
                targets = _random_targets(ours, rng)
                ours.step_flat(targets)
                theirs.step_flat(targets)
            calls, ours._calls = ours._calls, None  # both read through PyBullet's calls
            a, b = ours._read_raw(np.arange(4)), theirs._read_raw(np.arange(4))
            ours._calls = calls
            for x, y in zip(a, b, strict=True):
                np.testing.assert_array_equal(x, y)
            if not step:  # the reset took: humanoid 3's base is what PyBullet's own reset would be sent
                _, *base, _, _ = ours.reset_commands([3], state, [1])[0]
                np.testing.assert_allclose(a[0][3], np.concatenate(base), atol=1e-12)
    finally:
        ours.close()
        theirs.close()


def test_the_environment_variable_keeps_pybullets_python_calls(monkeypatch):
    monkeypatch.setenv(bullet_api.CALLS_VARIABLE, "python")
    world = BulletWorld(1)
    try:
        assert world._calls is None
        world.step_flat(world.flat_targets(np.tile([0.0, 0.0, 0.0, 1.0], (1, spec.NUM_BODIES, 1))))
    finally:
        world.close()


def test_a_client_id_outside_the_table_or_disconnected_has_no_handle():
    client = p.connect(p.DIRECT)
    p.disconnect(client)
    assert bullet_api.client_calls(client) is None
    assert bullet_api.client_calls(10**6) is None


def test_elf_symbols_of_files_without_a_symbol_table_or_not_elf(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("not an ELF file")
    with pytest.raises(ValueError, match="not a 64-bit little-endian ELF file"):
        bullet_api._elf_symbols(str(text), ("sPhysicsClients1",))
    assert bullet_api._elf_symbols(sys.executable, ("no_such_symbol_in_python",)) == {}
