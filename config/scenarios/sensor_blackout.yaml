# The world of the sensor fault runs: a plain straight row. The fault itself is injected by
# the harness through the simulator's parameters when it chooses (fault_blackout for no
# frames at all; fault_invalid_depth, fault_near_occlusion or fault_occluded_fraction for
# frames that keep coming with nothing usable in them).
name: sensor_blackout
description: Straight 1.5 m row, 20 m long, Jackal centred; the harness injects the sensor fault.
seed: 13
rover: jackal
lane_mode: centre
row:
  shape: straight
  length: 20.0
  spacing: 1.5
start:
  along: 0.5
  offset: 0.0
  heading_deg: 0.0
