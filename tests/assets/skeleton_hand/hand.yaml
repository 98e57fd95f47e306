# A robot built as the human skeleton: the analytic retargeting test (tests/test_retarget.py).
name: skeleton
mjcf: skeleton_hand.xml
palm_body: palm
joints:
  - thumb_1_x
  - thumb_1_y
  - thumb_1_z
  - thumb_2_x
  - thumb_2_y
  - thumb_2_z
  - thumb_3_x
  - thumb_3_y
  - thumb_3_z
  - index_1_x
  - index_1_y
  - index_1_z
  - index_2_x
  - index_2_y
  - index_2_z
  - index_3_x
  - index_3_y
  - index_3_z
  - middle_1_x
  - middle_1_y
  - middle_1_z
  - middle_2_x
  - middle_2_y
  - middle_2_z
  - middle_3_x
  - middle_3_y
  - middle_3_z
  - ring_1_x
  - ring_1_y
  - ring_1_z
  - ring_2_x
  - ring_2_y
  - ring_2_z
  - ring_3_x
  - ring_3_y
  - ring_3_z
  - little_1_x
  - little_1_y
  - little_1_z
  - little_2_x
  - little_2_y
  - little_2_z
  - little_3_x
  - little_3_y
  - little_3_z
actuators:
  default: {kp: 2.0, kd: 0.05, force_limit: 5.0}
default_pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
keypoints:
  - {human: wrist, site: wrist, weight: 1.0}
  - {human: thumb_cmc, site: thumb_cmc, weight: 1.0}
  - {human: thumb_mcp, site: thumb_mcp, weight: 1.0}
  - {human: thumb_ip, site: thumb_ip, weight: 1.0}
  - {human: thumb_tip, site: thumb_tip, weight: 1.0}
  - {human: index_mcp, site: index_mcp, weight: 1.0}
  - {human: index_pip, site: index_pip, weight: 1.0}
  - {human: index_dip, site: index_dip, weight: 1.0}
  - {human: index_tip, site: index_tip, weight: 1.0}
  - {human: middle_mcp, site: middle_mcp, weight: 1.0}
  - {human: middle_pip, site: middle_pip, weight: 1.0}
  - {human: middle_dip, site: middle_dip, weight: 1.0}
  - {human: middle_tip, site: middle_tip, weight: 1.0}
  - {human: ring_mcp, site: ring_mcp, weight: 1.0}
  - {human: ring_pip, site: ring_pip, weight: 1.0}
  - {human: ring_dip, site: ring_dip, weight: 1.0}
  - {human: ring_tip, site: ring_tip, weight: 1.0}
  - {human: little_mcp, site: little_mcp, weight: 1.0}
  - {human: little_pip, site: little_pip, weight: 1.0}
  - {human: little_dip, site: little_dip, weight: 1.0}
  - {human: little_tip, site: little_tip, weight: 1.0}
fingertip_sites: {thumb: thumb_tip, index: index_tip, middle: middle_tip, ring: ring_tip, little: little_tip}
# its tip sites are the human tip keypoints themselves: the centres of the fingertip pads
tip_sites: pad
collision_exclude: []
wrist_to_palm: {pos: [0.0, 0.0, 0.0], quat: [1.0, 0.0, 0.0, 0.0]}
object_scale: {scissors: 1.0, screwdriver: 1.0}
