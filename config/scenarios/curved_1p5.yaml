# The paper's curved vineyard: the centre line swings about 1.5 m sideways over about 21 m.
name: curved_1p5
description: S-curved row, 1.5 m spacing, 21 m long, centre line shifting 1.5 m to the left.
seed: 2
rover: jackal
lane_mode: centre
row:
  shape: s_curve
  length: 21.0
  spacing: 1.5
  s_curve_amplitude: 1.5
plants:
  spacing: 1.1
  canopy_density: 0.8
start:
  along: 0.5
  offset: 0.0
  heading_deg: 0.0
