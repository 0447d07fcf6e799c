# A headland turn to the right with the Husky: 2.5 m rows, two lanes to the right of the
# start lane, rows of slightly different lengths, a post-and-wire fence 6 m past the ends.
name: turn_right_husky
description: Block of 2.5 m rows, start lane plus two lanes to the right, uneven row ends, fence 6 m past them, Husky.
seed: 17
rover: husky
lane_mode: centre
row:
  spacing: 2.5
  length: 20.0
plants:
  spacing: 1.0
  canopy_width: 0.5
block:
  lanes_right: 2
  row_length_jitter: 1.0
headland:
  depth: 6.0
  boundary: fence
start:
  along: 0.0
  offset: 0.0
  heading_deg: 0.0
