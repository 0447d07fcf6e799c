# Clearpath Husky (A200) on ROS 2 Jazzy, D455 on the front of the top rail, pitched down 6 degrees.
#   vineyard-nav bringup --robot husky --namespace a200_0000
#   ros2 launch vineyard_nav navigation.launch.py robot:=husky namespace:=a200_0000
# Topics are relative, so the robot namespace (a200_0000) prefixes them all.
/**:
  ros__parameters:
    base_frame: base_link
    max_linear_speed: 0.4      # the paper's v_max; the platform does 1.0 m/s
    min_linear_speed: 0.0
    max_angular_speed: 0.5     # the paper's omega_max; the platform does 1.0 rad/s
    safety_margin: 0.4         # the paper's R for the Husky
    lane_mode: centre
    camera_x: 0.35
    camera_y: 0.0
    camera_z: 0.60
    camera_roll: 0.0
    camera_pitch: 0.1047   # 6 degrees down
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
    rover_length: 0.99
    rover_width: 0.67
    stand_off: 0.8             # must exceed rover_width / 2 + safety_margin (0.735 m)
/**/supervisor:
  ros__parameters:
    cmd_vel_topic: cmd_vel     # /a200_0000/cmd_vel through twist_mux (0.5 s timeout)
    cmd_vel_stamped: true      # Clearpath Jazzy takes TwistStamped
    publish_rate: 20.0
    autostart: false           # ros2 service call /a200_0000/supervisor/start std_srvs/srv/Trigger
/**/nmpc_controller:
  ros__parameters:
    # The 0.99 x 0.67 m Husky as three circles 0.33 m apart: each needs 0.373 m to cover
    # its third of the body, + 0.03 m. One disk at base_link would need 0.63 m.
    footprint_circles: 3
    footprint_length: 0.99
    obstacle_clearance: 0.40
