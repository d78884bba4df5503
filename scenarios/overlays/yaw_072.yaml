# One of the five object headings of the trial protocol (evenly spaced, 72 degrees apart).
object:
  yaw_deg: 72.0
