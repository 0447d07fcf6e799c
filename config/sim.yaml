# The built-in simulator (vineyard-nav demo / eval): a Jackal with a level D455 at 0.45 m,
# plain Twist on /cmd_vel, the realsense2_camera default topics, no namespace.
/**:
  ros__parameters:
    base_frame: base_link
    max_linear_speed: 0.4
    min_linear_speed: 0.0
    max_angular_speed: 0.5
    safety_margin: 0.3
    lane_mode: centre
    odom_topic: platform/odom/filtered   # the simulator's wheel odometry (drift and slip)
    camera_x: 0.20
    camera_y: 0.0
    camera_z: 0.45
    camera_roll: 0.0
    camera_pitch: 0.0
    camera_yaw: 0.0
    camera_frame: camera_depth_optical_frame
/**/row_detector:
  ros__parameters:
    cloud_topic: /camera/camera/depth/color/points
    # The simulated lane has weeds up to 0.45 m that the rover drives through (the world
    # does not collide with them): drop low green vegetation from the obstacle points.
    traversable_vegetation: true
    qos_reliability: reliable
    qos_depth: 2
/**/target_detector:
  ros__parameters:
    cloud_topic: /camera/camera/depth/color/points
/**/supervisor:
  ros__parameters:
    cmd_vel_topic: /cmd_vel
    cmd_vel_stamped: false
    publish_rate: 20.0
    autostart: true
    # The collision guard reads the same camera; the simulated weeds are driven through.
    cloud_topic: /camera/camera/depth/color/points
    guard_traversable_vegetation: true
/**/simulator:
  ros__parameters:
    cmd_vel_topic: /cmd_vel
    cmd_vel_stamped: false
    camera_rate: 15.0
/**/nmpc_controller:
  ros__parameters:
    # The 0.508 x 0.43 m Jackal as two circles 0.254 m apart: each needs 0.25 m to cover
    # its half of the body, + 0.03 m; R (0.3) is larger, so the radius is R. One disk at
    # base_link would need 0.36 m and could not pass a box in a 1.5 m row.
    footprint_circles: 2
    footprint_length: 0.508
    obstacle_clearance: 0.28
