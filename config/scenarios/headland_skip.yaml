# A turn that skips a row: three lanes of 1.5 m rows, so a row_skip of 1 takes the rover from
# lane 0 past lane 1 into lane 2 (3 m over) through open headland ground with end posts.
name: headland_skip
description: Block of three lanes of 1.5 m rows (start lane plus two to the left), open 5 m headland, Jackal.
seed: 19
rover: jackal
lane_mode: centre
row:
  spacing: 1.5
  length: 20.0
posts:
  end_posts: true
block:
  lanes_left: 2
headland:
  depth: 5.0
  boundary: none
start:
  along: 0.5
  offset: 0.0
  heading_deg: 0.0
