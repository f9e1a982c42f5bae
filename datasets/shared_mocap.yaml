# The small real MoCap recordings in ../shared/data/mocap (a checkout of this repo next to shared/), one per format.
# Used by the tests and as an example of a mixed-format manifest; the files stay where they are.
name: shared_mocap
root: ../../shared/data/mocap
clips:
  - {path: ase_poselib/amp_humanoid_walk.npy, weight: 1.0}
  - {path: ase_poselib/amp_humanoid_run.npy, weight: 1.0}
  - {path: bvh/bandai1_walk_normal_001.bvh, weight: 1.0}
  - {path: bvh/cmu_01_01_fairmotion.bvh, weight: 1.0, frames: [0, 300]}
  - {path: smpl_aistpp/aistpp_gBR_sBM_cAll_d04_mBR0_ch01.pkl, weight: 1.0}
