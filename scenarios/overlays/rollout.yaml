# Grasps tried in Drake before the robot tries them (close, lift, turn in a reduced scene: the hand,
# each sampled shape as a free body, the table), with the top-down and pinch families of candidates
# for low and flat objects (the fingertips may land on the table and slide along it while they
# close), and the fingers timed to touch the object together. 40 ranked grasps are offered so that
# enough of them are executable.
grasping:
  metric: rollout
  top_down: true
  pinch: true
  fingertips_on_table: true
  top: 40
trial:
  finger_timing: together
