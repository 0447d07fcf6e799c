# Clearpath Jackal (J100) on ROS 2 Jazzy, D455 on the front of the top plate.
#   vineyard-nav bringup --robot jackal --namespace j100_0000
#   ros2 launch vineyard_nav navigation.launch.py robot:=jackal namespace:=j100_0000
# Topics are relative, so the robot namespace (j100_0000) prefixes them all.
/**:
  ros__parameters:
    base_frame: base_link
    max_linear_speed: 0.4      # the paper's v_max; the platform does 2.0 m/s
    min_linear_speed: 0.0
    max_angular_speed: 0.5     # the paper's omega_max; the platform does 4.0 rad/s
    safety_margin: 0.3         # the paper's R for the Jackal
    lane_mode: centre
    odom_topic: platform/odom/filtered   # the EKF odometry of a Clearpath Jazzy base
    camera_x: 0.20
    camera_y: 0.0
    camera_z: 0.45
    camera_roll: 0.0
    camera_pitch: 0.0
    camera_yaw: 0.0
    camera_frame: camera_0_depth_optical_frame
/**/row_detector:
  ros__parameters:
    cloud_topic: sensors/camera_0/points
    depth_topic: sensors/camera_0/depth/image
    camera_info_topic: sensors/camera_0/depth/camera_info
    qos_reliability: reliable
    qos_depth: 2
    # Weeds and tall grass in the lane stop the rover as obstacles unless this is true
    # (the cloud needs its rgb field). Off: a green object lower than 0.5 m would be driven
    # into; turn it on where the lane is unmown and nothing green stands in it.
    traversable_vegetation: false
/**/target_detector:
  ros__parameters:
    cloud_topic: sensors/camera_0/points
/**/target_approach:
  ros__parameters:
    rover_length: 0.508
    rover_width: 0.43
    # The approach's NMPC keeps obstacle points off the same body as the row NMPC.
    footprint_circles: 2
    footprint_length: 0.508
    obstacle_clearance: 0.28
/**/supervisor:
  ros__parameters:
    # The collision guard reads the camera itself, with the Jackal's footprint.
    cloud_topic: sensors/camera_0/points
    depth_topic: sensors/camera_0/depth/image
    camera_info_topic: sensors/camera_0/depth/camera_info
    guard_rover_length: 0.508
    guard_rover_width: 0.43
    cmd_vel_topic: cmd_vel     # /j100_0000/cmd_vel through twist_mux (0.5 s timeout)
    cmd_vel_stamped: true      # Clearpath Jazzy takes TwistStamped
    publish_rate: 20.0
    autostart: false           # ros2 service call /j100_0000/supervisor/start std_srvs/srv/Trigger
/**/nmpc_controller:
  ros__parameters:
    # The 0.508 x 0.43 m Jackal as two circles 0.254 m apart: each needs 0.25 m to cover
    # its half of the body, + 0.03 m; R (0.3) is larger, so the radius is R. One disk at
    # base_link would need 0.36 m and could not pass a box in a 1.5 m row.
    footprint_circles: 2
    footprint_length: 0.508
    obstacle_clearance: 0.28
