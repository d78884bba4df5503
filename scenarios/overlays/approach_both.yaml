# Offer Algorithm 1 both candidate grids: the authors' approach points and the radial ones
# (about 1,200 candidates, twice the grasp evaluation). In E3: usn 75 / 120 against 69 with the
# authors' points alone; flat objects (tuna can, banana) gain. See docs/RESULTS.md.
grasping:
  approach_points: both
