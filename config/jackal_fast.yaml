# The Clearpath Jackal at 1.0 m/s in the row (the paper's 0.4, the platform's 2.0 m/s top):
# layered over config/jackal.yaml, these are core.speed_settings.speed_settings(1.0)
# (test/unit/test_speed_settings.py keeps them equal).
#   vineyard-nav bringup --robot jackal --params-file config/jackal_fast.yaml
#   ros2 launch vineyard_nav navigation.launch.py robot:=jackal params_file:=<share>/config/jackal_fast.yaml
# Measure it in the simulator: vineyard-nav eval --lockstep --seeds 3 --speed 1.0
# The Husky's top speed is the same 1.0 m/s: layer this file over config/husky.yaml.
# Already following the speed without a setting here: the NMPC's obstacle reach (horizon x
# v_max + 0.5 m), the collision guard's stop zone (0.2 s reaction + v^2 / 1.6 m/s^2 braking
# = 0.83 m at 1.0 m/s) and slow-down zone (1 s of travel more, 2.0 m in all), and the delay
# compensation (the commands applied since the frame).
/**:
  ros__parameters:
    max_linear_speed: 1.0
/**/nmpc_controller:
  ros__parameters:
    # 3.2 s ahead (2 s x sqrt(1.0 / 0.4)): 3.2 m at 1.0 m/s, inside the 6 m the fitter
    # sees. The turns are 2 m wide at omega_max 0.5 rad/s: with 2 s the rover parks in
    # front of a box in the row (the guard stops it 0.09 m short), with 3 s it passes.
    horizon: 32
    time_step: 0.1
/**/supervisor:
  ros__parameters:
    # Past the 2.0 m stop and slow-down zones at 1.0 m/s, with a metre to spare.
    guard_front_range: 4.0
    # The blind coast out of the row end at 0.75 v_max, the share 0.3 m/s is of 0.4.
    exit_speed: 0.75
/**/row_detector:
  ros__parameters:
    # The D455's useful range, whatever the speed: farther depth noise exceeds the border
    # tolerance.
    x_max: 6.0
