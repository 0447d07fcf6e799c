# Recovery test: the rover starts 30 degrees off the row direction and off-centre.
name: misaligned_start
description: Straight 1.5 m row, start heading error 30 deg to the left, 0.15 m right of centre.
seed: 10
rover: jackal
lane_mode: centre
row:
  spacing: 1.5
  length: 20.0
start:
  along: 1.0
  offset: -0.15
  heading_deg: 30.0
