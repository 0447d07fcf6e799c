# The tight S-curve of issue 17: 1.8 m rows whose centre line bends at a 12 m radius one way,
# then 12 m the other. The scenario gives the S by its shift, so the amplitude is the shift
# whose tightest bend is 12 m over this length, found by bisection on the centre line built:
#   python -c "from vineyard_nav.sim.families import s_curve_amplitude as a; print(a(15.0, 12.0))"
# prints 2.968 (sim.families.smallest_radius(15.0, 2.968) gives 12.00 m at both bends).
# Not in the default suite (tools.evaluation.evaluate.SUITE); run it with
#   vineyard-nav eval --lockstep --seeds 3 --speed 0.4 1.0 --scenarios s_curve_12
name: s_curve_12
description: S-curved row, 1.8 m spacing, 15 m long, bends of 12 m radius each way (2.97 m shift).
seed: 12
rover: jackal
lane_mode: centre
row:
  shape: s_curve
  length: 15.0
  spacing: 1.8
  s_curve_amplitude: 2.968
plants:
  spacing: 1.1
  canopy_density: 0.8
start:
  along: 0.5
  offset: 0.0
  heading_deg: 0.0
