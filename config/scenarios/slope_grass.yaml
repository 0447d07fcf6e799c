# Rough ground: uphill slope, cross slope (roll), bumps, grass and some tall weeds.
name: slope_grass
description: Straight 1.5 m row on a 4 deg slope with 5 deg cross slope, bumps, grass, weeds.
seed: 7
rover: jackal
lane_mode: centre
row:
  spacing: 1.5
  length: 20.0
terrain:
  slope_deg: 4.0
  cross_slope_deg: 5.0
  bump_height: 0.05
  bump_wavelength: 2.5
  resolution: 0.15
grass:
  density: 25.0
  max_height: 0.10
  weeds: 40
  weed_height: 0.45
start:
  along: 0.5
  offset: 0.0
  heading_deg: 0.0
