# Grasps tried in Drake before the robot tries them (close, lift, turn in a reduced scene: the hand,
# each sampled shape as a free body, the table), with the low objects' grasps: fingertips that may
# land on the table and the top-down family. 40 ranked grasps are offered so that enough of them are
# executable.
grasping:
  metric: rollout
  fingertips_on_table: true
  top_down: true
  top: 40
