# Grasps tried in Drake before the robot tries them (close, lift, turn in a reduced scene: the hand,
# each sampled shape as a free body, the table), with the top-down family of candidates for low and
# flat objects, and the fingers timed to touch the object together. 40 ranked grasps are offered so
# that enough of them are executable.
grasping:
  metric: rollout
  top_down: true
  top: 40
trial:
  finger_timing: together
