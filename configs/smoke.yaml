# CI-sized: a few iterations of tiny networks on the walk clip, to check the whole loop in about a minute.
seed: 0
data: {dataset: deepmimic, clips: [humanoid3d_walk], fallen_count: 16}
env: {envs_per_worker: 16, workers: 1, episode_length: 150, piece_min: 60, piece_max: 120}
model: {encoder: [64], policy: [64, 64], critic: [64, 64], discriminator: [64]}
ppo: {lr: 3.0e-4, rollout: 16, epochs: 2, minibatch: 256}
amp: {lr: 1.0e-4, replay: 4096, batch: 128, steps: 1, energy_weight: 0.1}
run: {max_samples: 2048, checkpoint_every: 4}
