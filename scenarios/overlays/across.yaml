# Overlay for default.yaml: the paper's second viewpoint, across the object
# facing the robot. Use: usn-drake run scenarios/default.yaml scenarios/overlays/across.yaml
perception:
  camera: camera_across
