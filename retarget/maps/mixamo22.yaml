# The 22-joint Mixamo-named skeleton of SMPL-derived data (HumanML3D / MoMask template.bvh: Hips, LeftUpLeg,
# LeftLeg, LeftFoot, LeftToe, ..., Spine, Spine1, Spine2, Neck, Head, LeftShoulder, LeftArm ...). Metres.
name: mixamo22
detect: [Hips, LeftUpLeg, LeftToe, Spine2, LeftForeArm]
units_to_m: 1.0
joints:
  pelvis: Hips
  torso: Spine1
  head: Neck
  right_upper_arm: RightArm
  right_lower_arm: RightForeArm
  right_hand: RightHand
  left_upper_arm: LeftArm
  left_lower_arm: LeftForeArm
  left_hand: LeftHand
  right_thigh: RightUpLeg
  right_shin: RightLeg
  right_foot: RightFoot
  left_thigh: LeftUpLeg
  left_shin: LeftLeg
  left_foot: LeftFoot
points:
  - {body: head, offset: [0.0, 0.0, 0.09], source: Head, weight: 0.5}
  - {body: right_foot, offset: [0.12, 0.0, -0.055], source: RightToe, weight: 0.5}
  - {body: left_foot, offset: [0.12, 0.0, -0.055], source: LeftToe, weight: 0.5}
