# The paper's narrow straight vineyard driven in the right half lane (two-way traffic).
name: narrow_right_lane
description: Straight row, 2.5 m spacing, rover must keep to the right half lane.
seed: 5
rover: jackal
lane_mode: right
row:
  shape: straight
  length: 20.0
  spacing: 2.5
plants:
  spacing: 1.0
start:
  along: 0.5
  offset: 0.0
  heading_deg: 0.0
