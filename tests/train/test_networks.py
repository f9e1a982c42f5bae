import math
import pickle

import pytest
import torch

from mhc.env.observations import POSE_SIZE, pose_feature_indices
from mhc.humanoid import spec
from mhc.train.amp import PARTS, PartDiscriminators, PoseFrames, ReplayBuffer, style_reward
from mhc.train.config import PPOConfig
from mhc.train.networks import ActingController, ActingPolicy, Controller, Critic, RunningNorm
from mhc.train.ppo import Rollout, compute_gae, ppo_update


def test_pose_feature_parts_cover_the_pose_once():
    assert pose_feature_indices(spec.BODY_NAMES, root=True) == list(range(POSE_SIZE))
    left, right = set(PARTS["upper_left"]), set(PARTS["upper_right"])
    assert set(PARTS["full_body"]) == set(range(POSE_SIZE))
    assert left & right == set(pose_feature_indices(("torso", "head"), root=False))  # only the shared trunk
    assert set(PARTS["root"]) < set(PARTS["lower_body"])


def test_running_norm_matches_the_batch_statistics():
    x = torch.randn(1000, 3) * torch.tensor([1.0, 5.0, 0.1]) + torch.tensor([2.0, -1.0, 0.0])
    norm = RunningNorm(3, clip=100.0)
    for chunk in x.split(137):
        norm.update(chunk)
    assert torch.allclose(norm.mean.float(), x.mean(0), atol=1e-5)
    assert torch.allclose(norm.var.float(), x.var(0, unbiased=False), rtol=1e-4)


def test_gae_by_hand_with_a_timeout_and_a_fall():
    # one env, 3 steps: step 1 times out (bootstrap 2.0), step 2 falls (terminal)
    r = Rollout.empty(3, 1, 4, 2)
    r.rewards[:, 0] = torch.tensor([1.0, 1.0, 1.0])
    r.values[:, 0] = torch.tensor([0.5, 0.5, 0.5])
    r.done[:, 0] = torch.tensor([0.0, 1.0, 1.0])
    r.bootstrap[1, 0] = 2.0
    g, lam = 0.9, 0.8
    adv, ret = compute_gae(r, torch.tensor([7.0]), g, lam)
    d2 = 1.0 - 0.5  # fall: no next value
    d1 = 1.0 + g * 2.0 - 0.5  # timeout: bootstrapped, no carry from step 2
    d0 = 1.0 + g * 0.5 - 0.5
    expected = torch.tensor([d0 + g * lam * d1, d1, d2])
    assert torch.allclose(adv[:, 0], expected) and torch.allclose(ret[:, 0], expected + 0.5)


def test_style_reward_and_shared_discriminator_shapes():
    logits = torch.tensor([[0.0] * 5, [-20.0] * 5, [20.0] * 5])
    r = style_reward(logits)
    assert torch.allclose(r[0], torch.log(torch.tensor(2.0)))  # D = 0.5 -> -log(0.5)
    assert r[1] < 1e-6 and torch.isclose(r[2], -torch.log(torch.tensor(1e-4)))  # clamped
    for separate in (False, True):
        d = PartDiscriminators(3, [16], separate)
        assert d(torch.randn(4, 3 * POSE_SIZE)).shape == (4, 5)


def test_shared_discriminator_equals_the_literally_masked_window_with_its_part_code():
    """The fast path multiplies only each part's weight columns; the reference zeroes the other parts' features of
    the full window and appends the one-hot code. Same logits, same input gradients (the gradient penalty's)."""
    torch.manual_seed(0)
    disc = PartDiscriminators(10, [64, 32])
    windows = torch.randn(9, 10 * POSE_SIZE, requires_grad=True)
    fast, slow = disc(windows), disc.masked_reference(windows)
    grad_fast = torch.autograd.grad(fast.pow(2).sum(), windows)[0]
    grad_slow = torch.autograd.grad(slow.pow(2).sum(), windows)[0]
    assert fast.shape == (9, len(PARTS))
    assert torch.allclose(fast, slow, atol=1e-6) and torch.allclose(grad_fast, grad_slow, atol=1e-6)
    root = list(PARTS).index("root")  # a part's logit ignores every feature outside the part
    outside = torch.ones(10 * POSE_SIZE, dtype=torch.bool)
    outside[getattr(disc, f"index_{root}")] = False
    changed = windows.detach().clone()
    changed[:, outside] += 1.0
    assert torch.allclose(disc(changed)[:, root], fast[:, root], atol=1e-6)


def test_pose_frames_give_each_envs_last_w_frames_padded_with_its_initial_pose():
    """Against a literal history (a list of poses per env), across resets and several wraps of a small ring."""
    torch.manual_seed(0)
    n, window, steps = 3, 4, 40
    frames = PoseFrames(2 * (window + 1) * n, n, window)
    start = torch.randn(n, POSE_SIZE)
    frames.start(torch.arange(n), start)
    history = [[start[i]] * window for i in range(n)]
    for t in range(steps):
        pose = torch.randn(n, POSE_SIZE)
        numbers = frames.push(pose)
        for i in range(n):
            history[i] = [*history[i][1:], pose[i]]
        expected = torch.stack([torch.cat(h) for h in history])
        assert torch.equal(frames.windows(numbers), expected)
        if t % 7 == 3:  # env 1 starts a new episode
            reset = torch.randn(1, POSE_SIZE)
            frames.start(torch.tensor([1]), reset)
            history[1] = [reset[0]] * window
    old = numbers.clone()
    for _ in range(2 * (window + 1)):
        frames.push(torch.randn(n, POSE_SIZE))
    assert not frames.alive(old).any()
    with pytest.raises(RuntimeError, match="overwritten"):
        frames.windows(old)
    other = PoseFrames(2 * (window + 1) * n, n, window)
    other.load_state_dict(frames.state_dict())
    assert torch.equal(other.windows(other.current), frames.windows(frames.current))


def test_replay_buffer_wraps_samples_only_live_windows_and_round_trips():
    frames = PoseFrames(12, 1, 2)
    frames.start(torch.arange(1), torch.zeros(1, POSE_SIZE))
    buf = ReplayBuffer(5, 2)
    for k in range(7):  # 7 windows of one env; the buffer keeps the last 5
        buf.add(frames.push(torch.full((1, POSE_SIZE), float(k + 1))))
    assert buf.count == 5
    generator = torch.Generator().manual_seed(0)
    drawn = buf.sample(200, generator, frames).reshape(200, 2, POSE_SIZE)[:, 1, 0]  # each window's newest frame
    assert set(drawn.tolist()) == {3.0, 4.0, 5.0, 6.0, 7.0}
    for k in range(8):  # 16 frames written (the initial one, 7, 8 more): a ring of 12 keeps frames 4-15, so the
        # windows ending at 3 (frames 2, 3) and 4 (frames 3, 4) are gone
        frames.push(torch.full((1, POSE_SIZE), 100.0 + k))
    drawn = buf.sample(200, generator, frames).reshape(200, 2, POSE_SIZE)[:, 1, 0]
    assert set(drawn.tolist()) == {5.0, 6.0, 7.0}
    other = ReplayBuffer(5, 2)
    other.load_state_dict(buf.state_dict())
    assert torch.equal(other.numbers, buf.numbers) and other.next == buf.next
    assert ReplayBuffer(5, 2).sample(4, generator, frames) is None  # empty: no replayed negatives


def test_bf16_update_measures_its_ratio_against_its_own_numerics():
    """At unchanged weights PPO's ratio must be 1. A bf16 forward pass rounds action means of |mean| ~0.4 by
    ~1e-3, which with σ = 0.055 over 28 DoF moves the ratio against the rollout's fp32 log-probabilities by
    ~16 % and clips a third of the samples; the bf16 update therefore recomputes its baseline first."""
    torch.manual_seed(0)
    obs_size = POSE_SIZE + 300
    controller, critic = Controller(obs_size, [64], [64, 64], -2.9), Critic(obs_size, [64], [64, 64])
    with torch.no_grad():
        controller.net.head[-1].weight.normal_(0.0, 0.1)
        controller.net.head[-1].bias.fill_(0.4)
    steps, n = 4, 256
    rollout = Rollout.empty(steps, n, obs_size, spec.NUM_DOFS)
    rollout.obs.normal_()
    rollout.weight.fill_(1.0)
    rollout.rewards.normal_()
    norm = RunningNorm(obs_size)
    with torch.no_grad():
        mean = controller(norm(rollout.obs.flatten(0, 1)))
        actions = mean + math.exp(controller.log_std) * torch.randn_like(mean)
        rollout.actions[:] = actions.reshape(steps, n, -1)
        rollout.log_probs[:] = controller.log_prob(mean, actions).reshape(steps, n)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            rounded = controller(norm(rollout.obs.flatten(0, 1))).float()
    drift = torch.exp(controller.log_prob(rounded, actions) - rollout.log_probs.flatten()) - 1
    assert drift.abs().mean() > 0.05  # the rounding this guards against is real at these means
    advantages, returns = compute_gae(rollout, torch.zeros(n), 0.99, 0.95)
    optimizer = torch.optim.Adam([*controller.parameters(), *critic.parameters()], lr=0.0)
    config = PPOConfig(epochs=1, minibatch=256)
    stats = ppo_update(controller, critic, norm(rollout.obs.flatten(0, 1)), optimizer, rollout, advantages, returns, config,
                       torch.Generator().manual_seed(0), autocast=True)  # fmt: skip
    assert stats["clip_fraction"] == 0.0 and abs(stats["kl"]) < 1e-6


def test_the_bf16_acting_copy_gives_the_autocast_means_and_follows_the_weights_on_sync():
    torch.manual_seed(0)
    controller = Controller(POSE_SIZE + 300, [64], [64, 64], -2.9)
    obs = torch.randn(32, POSE_SIZE + 300)
    acting, plain = ActingController(controller, bf16=True), ActingController(controller, bf16=False)
    with torch.no_grad():
        assert torch.equal(plain(obs), controller(obs))
        with torch.autocast("cpu", dtype=torch.bfloat16):
            reference = controller(obs).float()
        assert acting(obs).dtype == torch.float32 and torch.equal(acting(obs), reference)
        for parameter in controller.parameters():  # an update moves the weights: the copy keeps the old ones
            parameter.add_(0.05)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            moved = controller(obs).float()
        assert not torch.equal(acting(obs), moved)
        acting.sync()
        assert torch.equal(acting(obs), moved)


def test_the_acting_policy_acts_around_the_normalised_means_and_its_pickled_copy_acts_the_same():
    torch.manual_seed(0)
    controller, norm = Controller(POSE_SIZE + 300, [64], [64, 64], -2.9), RunningNorm(POSE_SIZE + 300)
    norm.update(torch.randn(100, POSE_SIZE + 300) * 3 + 1)
    obs, noise = torch.randn(16, POSE_SIZE + 300), torch.randn(16, 28)
    policy = ActingPolicy(norm, ActingController(controller, bf16=False), math.exp(-2.9))
    action = policy(obs, noise)
    with torch.no_grad():
        mean = controller(norm(obs))
    assert torch.equal(action, mean + math.exp(-2.9) * noise)
    # the log-probability from the noise alone is the one of the action under the means, by hand
    by_hand = (-0.5 * noise**2 - (-2.9) - 0.5 * math.log(2 * math.pi)).sum(-1)
    assert torch.allclose(controller.noise_log_prob(noise), by_hand, rtol=1e-6)
    assert torch.allclose(controller.log_prob(mean, action), by_hand, rtol=1e-5)
    assert policy.on_cpu() is policy and torch.equal(pickle.loads(pickle.dumps(policy))(obs, noise), action)


def test_fused_adam_steps_as_torch_adam_and_stays_fused_when_it_loads_an_unfused_state():
    from mhc.train.trainer import adam, load_optimizer

    torch.manual_seed(0)
    weights = [torch.randn(64, 32), torch.randn(32)]
    grads = [[torch.randn_like(w) for w in weights] for _ in range(5)]
    fused_params, plain_params = ([torch.nn.Parameter(w.clone()) for w in weights] for _ in range(2))
    fused = adam(fused_params, lr=1e-2, weight_decay=1e-4)
    plain = torch.optim.Adam(plain_params, lr=1e-2, weight_decay=1e-4)
    try:  # torch has a fused CPU Adam from 2.4 (pyproject allows 2.1)
        torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], fused=True)
        has_fused = True
    except (RuntimeError, TypeError, ValueError):
        has_fused = False
    assert bool(fused.param_groups[0]["fused"]) == has_fused and not plain.param_groups[0]["fused"]
    for step in grads:
        for opt, params in ((fused, fused_params), (plain, plain_params)):
            for p, g in zip(params, step, strict=True):
                p.grad = g.clone()
            opt.step()
    for a, b in zip(fused_params, plain_params, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    load_optimizer(fused, plain.state_dict())  # an unfused checkpoint: its moments, this optimizer's kernel
    assert bool(fused.param_groups[0]["fused"]) == has_fused
    assert torch.equal(fused.state[fused_params[0]]["exp_avg"], plain.state[plain_params[0]]["exp_avg"])


def test_native_bf16_follows_the_cpus_bf16_units_on_x86():
    """On an x86 CPU bfloat16 is native with AMX or AVX512-BF16 only (torch emulates it elsewhere); other CPUs
    are timed (a bool either way)."""
    import platform

    from mhc.train.networks import native_bf16

    cpu = torch.device("cpu")
    if platform.machine().lower() in ("x86_64", "amd64"):
        expected = torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()
        assert native_bf16(cpu) is expected
    else:
        assert isinstance(native_bf16(cpu), bool)
