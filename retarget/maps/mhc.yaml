# Our own 15 bodies by name (z-up metres): keypoints already in mhc's body order, and the retargeting self-test.
name: mhc
detect: [pelvis, torso, right_upper_arm, left_shin]
units_to_m: 1.0
joints: {pelvis: pelvis, torso: torso, head: head, right_upper_arm: right_upper_arm, right_lower_arm: right_lower_arm,
         right_hand: right_hand, left_upper_arm: left_upper_arm, left_lower_arm: left_lower_arm, left_hand: left_hand,
         right_thigh: right_thigh, right_shin: right_shin, right_foot: right_foot, left_thigh: left_thigh,
         left_shin: left_shin, left_foot: left_foot}
