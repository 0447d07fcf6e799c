# Static obstacles inside the lane, each leaving room to pass on one side.
name: obstacle_in_row
description: Straight 1.5 m row with a box left of centre at 8 m and a post right of centre at 14 m.
seed: 8
rover: jackal
lane_mode: centre
row:
  spacing: 1.5
  length: 20.0
obstacles:
  - id: box_8m
    kind: box
    along: 8.0
    lateral: 0.3
    size: [0.3, 0.3, 0.4]
    colour: "#8c8c8c"
  - id: post_14m
    kind: post
    along: 14.0
    lateral: -0.25
    size: [0.08, 0.08, 1.0]
    colour: "#6e5a46"
start:
  along: 0.5
  offset: 0.0
  heading_deg: 0.0
