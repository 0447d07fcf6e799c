# Fruit boxes at the foot of the vines to approach (the paper's target approach task).
name: target_box
description: Straight 1.5 m row with a red fruit box on the left at 10 m and an orange one on the right at 16 m.
seed: 9
rover: jackal
lane_mode: centre
row:
  spacing: 1.5
  length: 20.0
targets:
  - id: fruit_box_red
    along: 10.0
    side: left
    colour: red
  - id: fruit_box_orange
    along: 16.0
    side: right
    colour: orange
start:
  along: 0.5
  offset: 0.0
  heading_deg: 0.0
