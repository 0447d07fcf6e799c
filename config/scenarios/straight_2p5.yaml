# The paper's real straight vineyard (about 2.5 m between rows), driven by the Husky.
name: straight_2p5
description: Straight row, 2.5 m spacing, 20 m long, Husky.
seed: 3
rover: husky
lane_mode: centre
row:
  shape: straight
  length: 20.0
  spacing: 2.5
plants:
  spacing: 1.0
  canopy_width: 0.5
start:
  along: 0.0
  offset: 0.0
  heading_deg: 0.0
