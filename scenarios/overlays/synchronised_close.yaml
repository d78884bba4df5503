# Close the fingers so that all three reach the planner's contact angles together
# (trial.synchronised_close): none arrives first and pushes the object alone.
trial:
  synchronised_close: true
