# The default on a 2-core CPU: the paper's recipe (all masks, M+, fallen and catch-up starts) with networks and
# batches sized for this budget. docs/architecture.md (Training) says what differs from paper.yaml and why.
seed: 0
data: {dataset: deepmimic, mplus: true, fallen_count: 128}
env: {envs_per_worker: 64, workers: 2, horizon: 10, episode_length: 300, no_termination_fraction: 0.1,
      p_fallen: 0.1, masks: true, p_joint_mask: 0.5, compiled: true}
model: {encoder: [512, 256], policy: [512, 512], critic: [512, 512], discriminator: [512, 256], log_std: -2.9}
ppo: {gamma: 0.99, lam: 0.95, clip: 0.2, lr: 1.0e-4, rollout: 32, epochs: 2, minibatch: 1024, bf16: true}
amp: {window: 10, lr: 5.0e-5, grad_penalty: 5.0, logit_reg: 0.05, replay: 50000, batch: 512, steps: 2, energy_weight: 0.1, bf16: true}
run: {checkpoint_every: 100}
