# SMPL's 24 joints (names as in the AIST++/MoMask SMPL-24 BVH). No SMPL model file can be shipped, so the SMPL
# reader poses this rest skeleton: the mean-shape rest offsets, in cm, y-up, copied from the OFFSETs of that BVH.
name: smpl24
detect: [Pelvis, Left_hip, Right_knee, Left_elbow]
units_to_m: 0.01
joints:
  pelvis: Pelvis
  torso: Spine2
  head: Neck
  right_upper_arm: Right_shoulder
  right_lower_arm: Right_elbow
  right_hand: Right_wrist
  left_upper_arm: Left_shoulder
  left_lower_arm: Left_elbow
  left_hand: Left_wrist
  right_thigh: Right_hip
  right_shin: Right_knee
  right_foot: Right_ankle
  left_thigh: Left_hip
  left_shin: Left_knee
  left_foot: Left_ankle
points:
  - {body: right_foot, offset: [0.12, 0.0, -0.055], source: Right_foot, weight: 0.5}
  - {body: left_foot, offset: [0.12, 0.0, -0.055], source: Left_foot, weight: 0.5}
  - {body: head, offset: [0.0, 0.0, 0.09], source: Head, weight: 0.5}
skeleton:  # SMPL joint order (the order of the 72 pose parameters)
  names: [Pelvis, Left_hip, Right_hip, Spine1, Left_knee, Right_knee, Spine2, Left_ankle, Right_ankle, Spine3,
          Left_foot, Right_foot, Neck, Left_collar, Right_collar, Head, Left_shoulder, Right_shoulder, Left_elbow,
          Right_elbow, Left_wrist, Right_wrist, Left_palm, Right_palm]
  parents: [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]
  offsets:
    - [-0.179506, -22.333345, 2.821913]
    - [6.951974, -9.140623, -0.681533]
    - [-6.767048, -9.052170, -0.431982]
    - [-0.253288, 10.896323, -2.669631]
    - [3.427654, -37.519855, -0.449580]
    - [-3.829005, -38.256897, -0.885003]
    - [0.548704, 13.518043, 0.109247]
    - [-1.359570, -39.796059, -4.369333]
    - [1.577377, -39.841461, -4.231180]
    - [0.145701, 5.292222, 2.542457]
    - [2.635814, -5.579078, 11.928840]
    - [-2.537174, -4.814398, 12.334795]
    - [-0.277840, 21.387037, -4.285703]
    - [7.884473, 12.174932, -3.408961]
    - [-8.175920, 11.883285, -3.861528]
    - [0.515184, 6.496960, 5.134897]
    - [9.097692, 3.046888, -0.886815]
    - [-9.601238, 3.255117, -0.914307]
    - [25.961220, -1.277207, -2.745643]
    - [-25.374195, -1.332924, -2.140099]
    - [24.923361, 0.898606, -0.117091]
    - [-25.529810, 0.777228, -0.555919]
    - [8.404213, -0.816156, -1.494537]
    - [-8.462191, -0.611722, -1.031508]
