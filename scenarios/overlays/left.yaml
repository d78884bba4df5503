# The first viewpoint: the depth camera left of the robot (the default).
perception:
  camera: camera_left
