# A worker steps out of the canopy into the lane about 1 m ahead of the rover, stands there
# for 4 s, then walks back through the gap in the vines and away along the next lane.
# Timed for the paper's 0.4 m/s: the walk starts when the rover is 7.8 m down the row, and
# 1.5 s later the worker stands on the centre line 1 m in front of the Jackal's bumper.
name: person_steps_out
description: Straight 1.5 m row; a person steps out of a canopy gap on the left 1 m ahead of the rover, stands 4 s, walks back through the gap and away.
seed: 12
rover: jackal
lane_mode: centre
row:
  spacing: 1.5
  length: 20.0
plants:
  missing: [[1, 9]]  # the gap at 9.9 m in the left row the worker steps through
people:
  - id: worker
    trigger_along: 7.8
    path:
      - {along: 9.9, lateral: 1.4, time: 0.0}
      - {along: 9.9, lateral: 0.0, time: 1.5, wait: 4.0}
      - {along: 9.9, lateral: 1.4, time: 7.0}
      - {along: 14.9, lateral: 1.4, time: 11.0}
    size: [0.45, 0.3, 1.7]
    colour: orange
start:
  along: 0.5
  offset: 0.0
  heading_deg: 0.0
