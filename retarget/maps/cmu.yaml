# CMU mocap, cgspeed-style skeleton (31 joints: Hips, LHipJoint, LeftUpLeg ... RThumb), as in the CMU BVH
# conversions and ASE's poselib tpose. Units: CMU units (x 0.056444 = metres, the scale ASE uses).
name: cmu
detect: [LHipJoint, RHipJoint, LeftUpLeg, LeftForeArm]
units_to_m: 0.056444
joints:
  pelvis: Hips
  torso: Spine1
  head: Head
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
  - {body: right_foot, offset: [0.12, 0.0, -0.03], source: RightToeBase, weight: 0.5}
  - {body: left_foot, offset: [0.12, 0.0, -0.03], source: LeftToeBase, weight: 0.5}
