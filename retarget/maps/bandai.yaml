# Bandai-Namco Research Motion Dataset (22 joints: joint_Root, Hips, Spine, Chest ... Toes_R), centimetres.
name: bandai
detect: [joint_Root, UpperLeg_L, LowerArm_R]
units_to_m: 0.01
joints:
  pelvis: Hips
  torso: Chest
  head: Head
  right_upper_arm: UpperArm_R
  right_lower_arm: LowerArm_R
  right_hand: Hand_R
  left_upper_arm: UpperArm_L
  left_lower_arm: LowerArm_L
  left_hand: Hand_L
  right_thigh: UpperLeg_R
  right_shin: LowerLeg_R
  right_foot: Foot_R
  left_thigh: UpperLeg_L
  left_shin: LowerLeg_L
  left_foot: Foot_L
points:
  - {body: right_foot, offset: [0.12, 0.0, -0.03], source: Toes_R, weight: 0.5}
  - {body: left_foot, offset: [0.12, 0.0, -0.03], source: Toes_L, weight: 0.5}
