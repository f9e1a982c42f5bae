import pytest
import torch

from mhc.train.config import config_from_dict, config_to_dict, load_config
from tests.conftest import REPO


@pytest.mark.parametrize("name", ["default", "smoke", "paper"])
def test_shipped_configs_load_and_round_trip(name):
    config = load_config(REPO / "configs" / f"{name}.yaml")
    assert config_from_dict(config_to_dict(config)) == config


def test_overrides_win_over_the_file_and_are_typed():
    config = load_config(REPO / "configs" / "smoke.yaml", {"ppo.lr": "1e-3", "env.workers": 2, "data.clips": "[a, b]"})
    assert config.ppo.lr == pytest.approx(1e-3) and config.env.workers == 2 and config.data.clips == ["a", "b"]
    assert config.env.envs_per_worker == 16  # from the file


def test_unknown_keys_and_wrong_types_name_the_file_and_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("ppo: {lrr: 0.1}\n")
    with pytest.raises(ValueError, match=r"bad\.yaml.*lrr"):
        load_config(bad)
    bad.write_text("env: {workers: two}\n")
    with pytest.raises(ValueError, match=r"bad\.yaml: env\.workers: expected a number"):
        load_config(bad)
    bad.write_text("ppo: [unclosed\n")
    with pytest.raises(ValueError, match=r"bad\.yaml: not valid YAML"):
        load_config(bad)
    with pytest.raises(ValueError, match="amp.window"):
        load_config(None, {"amp.window": 1})
    with pytest.raises(ValueError, match="env.actuator must be one of stable_pd, servo, got 'torque'"):
        load_config(None, {"env.actuator": "torque"})
    servo = load_config(None, {"env.actuator": "servo", "env.solver_iterations": 20}).env.physics()
    assert (servo.actuator, servo.solver_iterations) == ("servo", 20)
    with pytest.raises(ValueError, match="env.stable_pd_solver must be one of batched, bullet, got 'gpu'"):
        load_config(None, {"env.stable_pd_solver": "gpu"})
    assert load_config(None, {"env.stable_pd_solver": "bullet"}).env.physics().stable_pd_solver == "bullet"
    assert load_config(None).env.physics().stable_pd_solver == "batched"


def test_the_compiled_env_is_the_default_and_an_older_checkpoint_keeps_the_eager_one():
    """A config without env.compiled trains with the compiled env; a checkpoint's config saved before the key
    existed (its run stepped the eager env) loads with it off, so that a resumed run steps as it did."""
    assert load_config(None).env.compiled and load_config(None, {"env.compiled": "false"}).env.compiled is False
    saved = config_to_dict(load_config(REPO / "configs" / "smoke.yaml"))
    del saved["env"]["compiled"]
    assert config_from_dict(saved).env.compiled is False
    saved["env"]["compiled"] = True
    assert config_from_dict(saved).env.compiled is True


def test_the_configured_physics_reaches_the_env_and_goes_with_the_checkpoint(tmp_path):
    from mhc.evaluate.harness import ControllerPolicy
    from mhc.train.trainer import Trainer

    overrides = {"env.actuator": "servo", "env.solver_iterations": 12, "env.p_fallen": 0.0, "env.envs_per_worker": 2}
    trainer = Trainer(load_config(REPO / "configs" / "smoke.yaml", overrides), tmp_path, tensorboard=False)
    try:
        assert (trainer.env.pool.config.actuator, trainer.env.pool.config.solver_iterations) == ("servo", 12)
        trainer.save()
    finally:
        trainer.close()
    physics = ControllerPolicy.from_checkpoint(str(tmp_path)).physics  # evaluate and play run in this physics
    assert (physics.actuator, physics.solver_iterations) == ("servo", 12)


@pytest.mark.parametrize("slow_bf16", [False, True])
def test_bf16_runs_only_where_the_learner_computes_it_natively_unless_asked(tmp_path, slow_bf16):
    """ppo.bf16 and amp.bf16 on a CPU without native bfloat16 (emulated, many times slower than float32) train
    in float32 and say so in one logged line; run.slow_bf16 keeps them. Either way on any machine: the branch
    taken follows native_bf16."""
    from mhc.train.networks import native_bf16
    from mhc.train.trainer import Trainer

    overrides = {"env.p_fallen": 0.0, "env.envs_per_worker": 2, "ppo.bf16": True, "amp.bf16": True,
                 "run.slow_bf16": slow_bf16}  # fmt: skip
    messages = []
    trainer = Trainer(load_config(REPO / "configs" / "smoke.yaml", overrides), tmp_path, log=messages.append,
                      tensorboard=False)  # fmt: skip
    try:
        on = slow_bf16 or native_bf16(torch.device("cpu"))
        assert (trainer.ppo_bf16, trainer.amp_bf16) == (on, on)
        assert (trainer.acting.bf16_copy is not None) == on
        notes = [m for m in messages if "trains in float32" in m]
        assert len(notes) == (0 if on else 1)
        assert not notes or notes[0].startswith("ppo.bf16 and amp.bf16: the learner's cpu has no native bfloat16")
    finally:
        trainer.close()


def test_training_with_two_env_workers_resumes_bit_for_bit(tmp_path):
    """With workers > 1 the trainer's env is a ShardedVecEnv: each worker's env buffers, sampler and physics go
    into the checkpoint and come back in its own process. With bf16 the rollout acts with a bf16 copy of the
    controller, which the resumed run must rebuild from the checkpoint's weights."""
    from mhc.env.sharded import ShardedVecEnv
    from mhc.train.trainer import Trainer

    overrides = {"env.workers": 2, "env.envs_per_worker": 4, "env.p_fallen": 0.0, "ppo.minibatch": 64,
                 "ppo.bf16": True, "run.slow_bf16": True}  # bf16 on any CPU: the copy is what is tested
    config = load_config(REPO / "configs" / "smoke.yaml", overrides)
    straight = Trainer(config, tmp_path, tensorboard=False)
    try:
        assert isinstance(straight.env, ShardedVecEnv)
        for _ in range(2):
            straight.iterate()
        straight.save()
        for _ in range(2):
            straight.iterate()
        resumed = Trainer(config, tmp_path, resume=True, tensorboard=False)
        try:
            for _ in range(2):
                resumed.iterate()
            assert resumed.samples == straight.samples
            assert torch.equal(resumed.obs, straight.obs)
            for key, value in straight.controller.state_dict().items():
                assert torch.equal(resumed.controller.state_dict()[key], value), key
        finally:
            resumed.close()
    finally:
        straight.close()
