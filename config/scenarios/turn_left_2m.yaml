# A headland turn to the left: a block of three lanes in 2.0 m rows, closed by a hedge 5 m
# past the row ends; the rover leaves lane 0 and comes back up lane 1 (or lane 2).
name: turn_left_2m
description: Block of 2.0 m rows, start lane plus two lanes to the left, hedge 5 m past the row ends, Jackal.
seed: 16
rover: jackal
lane_mode: centre
row:
  spacing: 2.0
  length: 20.0
block:
  lanes_left: 2
headland:
  depth: 5.0
  boundary: hedge
start:
  along: 0.5
  offset: 0.0
  heading_deg: 0.0
