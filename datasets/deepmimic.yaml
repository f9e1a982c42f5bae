# The DeepMimic clips that ship inside pybullet (pybullet_data/data/motions/humanoid3d_*.txt): mhc's embedded default.
# Paths resolve inside the installed pybullet_data. weight: relative sampling weight; frames: optional [start, end) at 30 Hz.
name: deepmimic
root: pybullet_data
clips:
  - {path: data/motions/humanoid3d_backflip.txt, format: deepmimic, weight: 1.0}
  - {path: data/motions/humanoid3d_cartwheel.txt, format: deepmimic, weight: 1.0}
  - {path: data/motions/humanoid3d_crawl.txt, format: deepmimic, weight: 1.0}
  - {path: data/motions/humanoid3d_dance_a.txt, format: deepmimic, weight: 1.0}
  - {path: data/motions/humanoid3d_dance_b.txt, format: deepmimic, weight: 1.0}
  - {path: data/motions/humanoid3d_getup_facedown.txt, format: deepmimic, weight: 1.0}
  - {path: data/motions/humanoid3d_getup_faceup.txt, format: deepmimic, weight: 1.0}
  - {path: data/motions/humanoid3d_jump.txt, format: deepmimic, weight: 1.0}
  - {path: data/motions/humanoid3d_kick.txt, format: deepmimic, weight: 1.0}
  - {path: data/motions/humanoid3d_punch.txt, format: deepmimic, weight: 1.0}
  - {path: data/motions/humanoid3d_roll.txt, format: deepmimic, weight: 1.0}
  - {path: data/motions/humanoid3d_run.txt, format: deepmimic, weight: 1.0}
  - {path: data/motions/humanoid3d_spin.txt, format: deepmimic, weight: 1.0}
  - {path: data/motions/humanoid3d_spinkick.txt, format: deepmimic, weight: 1.0}
  - {path: data/motions/humanoid3d_walk.txt, format: deepmimic, weight: 1.0}
