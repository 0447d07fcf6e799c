# The curved vineyard as a block: two lanes of S-curved 1.5 m rows (the start lane and one to
# the left), closed by a hedge 5 m past the ends, for turns between curved rows.
name: curved_block
description: Block of two lanes of S-curved 1.5 m rows, 21 m long, hedge 5 m past the ends, Jackal.
seed: 20
rover: jackal
lane_mode: centre
row:
  shape: s_curve
  length: 21.0
  spacing: 1.5
  s_curve_amplitude: 1.5
block:
  lanes_left: 1
headland:
  depth: 5.0
  boundary: hedge
start:
  along: 0.5
  offset: 0.0
  heading_deg: 0.0
