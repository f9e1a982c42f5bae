# The paper's sizes and the official code's published PPO settings (appendix of Shrestha et al. 2024).
# Far too slow for 2 CPU cores; meant for a GPU learner with many physics workers.
seed: 0
data: {dataset: deepmimic, mplus: true, fallen_count: 512}
env: {envs_per_worker: 64, workers: 16, horizon: 10, episode_length: 300, no_termination_fraction: 0.1,
      p_fallen: 0.1, masks: true, p_joint_mask: 0.5}
model:
  encoder: [1024, 512]
  policy: [1024, 1024]
  critic: [1024, 1024]
  discriminator: [1024, 512]
  log_std: -2.9
  separate_discriminators: false
ppo: {gamma: 0.99, lam: 0.95, clip: 0.2, lr: 2.0e-5, rollout: 32, epochs: 5, minibatch: 16384}
amp: {window: 10, lr: 1.0e-5, grad_penalty: 5.0, logit_reg: 0.05, replay: 200000, batch: 4096, steps: 5, energy_weight: 1.0}
run: {checkpoint_every: 50, device: auto}
