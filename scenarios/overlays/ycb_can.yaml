# Overlay for default.yaml: the YCB tomato soup can instead of the mustard bottle.
object:
  name: 005_tomato_soup_can
  yaw_deg: 0.0
