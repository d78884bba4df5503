# Offer Algorithm 1 both candidate grids: the authors' approach points and the radial ones
# (about 1,200 candidates, twice the grasp evaluation). In E3: usn 75 / 120 against 72 with the
# authors' points alone on the same code (not a significant gain); the tuna can gains. See docs/RESULTS.md.
grasping:
  approach_points: both
