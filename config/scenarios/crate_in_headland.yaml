# A harvest crate left in the headland on the exit line, 1.5 m past the row end: the rover
# must stop at the row end (the goal is 0.5 m past it) or go around, not drive on into it.
name: crate_in_headland
description: Straight 1.5 m row with a 0.4 x 0.4 x 0.5 m crate on the centre line 1.5 m past the row end.
seed: 14
rover: jackal
lane_mode: centre
row:
  spacing: 1.5
  length: 20.0
obstacles:
  - id: crate
    kind: box
    along: 21.5
    lateral: 0.0
    size: [0.4, 0.4, 0.5]
    colour: "#9a7b4f"
start:
  along: 0.5
  offset: 0.0
  heading_deg: 0.0
