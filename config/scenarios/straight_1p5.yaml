# Default world: the paper's simulated straight vineyard (about 1.5 m between rows).
name: straight_1p5
description: Straight row, 1.5 m spacing, 20 m long, Jackal starting centred.
seed: 1
rover: jackal
lane_mode: centre
row:
  shape: straight
  length: 20.0
  spacing: 1.5
  rows_per_side: 2
plants:
  spacing: 1.1
  jitter: 0.08
  canopy_density: 0.8
start:
  along: 0.5
  offset: 0.0
  heading_deg: 0.0
