# A serpentine mission over four lanes of 1.8 m rows: up lane 0, down lane 1, up lane 2,
# down lane 3, turning at both ends; hedges close both headlands and the row ends are uneven.
name: serpentine_4
description: Block of four lanes of 1.8 m rows (start lane plus three to the left), uneven row ends, hedges 5 m past both ends, Jackal.
seed: 18
rover: jackal
lane_mode: centre
row:
  spacing: 1.8
  length: 20.0
block:
  lanes_left: 3
  row_length_jitter: 1.5
headland:
  depth: 5.0
  boundary: hedge
  start_boundary: true
start:
  along: 0.5
  offset: 0.0
  heading_deg: 0.0
