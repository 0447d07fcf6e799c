# The paper's pergola vineyard: 4 m between rows under a foliage roof that hides the sky.
name: pergola_4
description: Pergola, 4 m spacing, roof at 2.3 m, Husky centred.
seed: 4
rover: husky
lane_mode: centre
row:
  shape: straight
  length: 20.0
  spacing: 4.0
plants:
  spacing: 1.2
  canopy_bottom: 0.6
  canopy_top: 1.7
  canopy_width: 0.5
  canopy_density: 0.6
posts:
  height: 2.3
  line_post_every: 4
pergola:
  enabled: true
  height: 2.3
  thickness: 0.3
  density: 0.85
start:
  along: 0.0
  offset: 0.0
  heading_deg: 0.0
