"""The numba action map against the torch one it replaces in the compiled env."""

import numpy as np
import pytest
import torch

from mhc.env.actions import ActionMap


@pytest.mark.parametrize("centre", ["zero", "mid"])
def test_the_compiled_action_map_equals_the_torch_one(centre):
    """Random actions past [-1, 1] (clipped), zeros and near-zero rotation vectors (the exp map's series)."""
    actions = ActionMap(centre)
    action = torch.rand(32, 28, generator=torch.Generator().manual_seed(0)) * 2.4 - 1.2
    action[0], action[1, :3] = 0.0, 1e-6
    joint_quat, flat = actions.to_pd_targets(action)
    got_action, got_quat, got_flat = actions.to_pd_targets_compiled(action.numpy())
    assert torch.equal(got_action, action.clamp(-1.0, 1.0))  # the clipped actions, for the energy and next step
    assert got_flat.dtype == np.float64 and got_flat.shape == tuple(flat.shape)
    assert (got_quat - joint_quat).abs().max() <= 2.4e-7  # float32 both, sin and cos of different libraries
    assert np.abs(got_flat - flat.double().numpy()).max() <= 2.4e-7
    assert np.abs(got_flat - got_flat.astype(np.float32)).max() == 0.0  # float32 values, as the torch map's


def test_a_non_finite_action_is_refused_before_anything_is_written():
    actions = ActionMap()
    action = np.zeros((4, 28), np.float32)
    action[1, 3], action[3, 0] = np.nan, np.inf
    with pytest.raises(ValueError, match=r"^actions of envs 1, 3 are not finite \(NaN or inf\)$"):
        actions.to_pd_targets_compiled(action)
