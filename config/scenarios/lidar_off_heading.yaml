# The paper's lidar comparison: a Husky navigating by a Velodyne VLP-16 on a 1.5 m mast
# in the real straight vineyard's 2.5 m rows, starting 12 degrees off the row direction.
name: lidar_off_heading
description: Straight 2.5 m row, Husky with a VLP-16 at 1.5 m as its navigation sensor, start heading 12 deg to the left.
seed: 15
rover: husky
lane_mode: centre
sensor: lidar
lidar:
  rings: 16
  min_elevation_deg: -15.0
  max_elevation_deg: 15.0
  range_noise: 0.01
  mount: {x: 0.0, y: 0.0, z: 1.5, roll_deg: 0.0, pitch_deg: 0.0, yaw_deg: 0.0}
row:
  spacing: 2.5
  length: 20.0
plants:
  spacing: 1.0
  canopy_width: 0.5
start:
  along: 0.5
  offset: 0.0
  heading_deg: 12.0
# The lidar's lowest beam meets the ground 5.6 m ahead, and every frame must show ground
# there: the open ground past the row end reaches beyond it.
headland:
  depth: 8.0
