# Rank Algorithm 1's best grasps by Drake rollouts over the sampled shapes (close, lift, turn in a
# reduced scene: the hand, the shape, the table), not by epsilon alone.
grasping:
  metric: rollout
