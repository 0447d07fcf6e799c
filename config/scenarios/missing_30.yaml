# Gappy rows: 30 % of the vines missing at random plus a three-plant gap on the left.
name: missing_30
description: Straight 1.5 m row with 30 % missing plants and a long gap on the left row.
seed: 6
rover: jackal
lane_mode: centre
row:
  spacing: 1.5
  length: 20.0
plants:
  missing_fraction: 0.3
  missing: [[1, 8], [1, 9], [1, 10]]
start:
  along: 0.5
  offset: 0.0
  heading_deg: 0.0
