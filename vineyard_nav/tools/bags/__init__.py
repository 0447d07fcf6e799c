"""ROS 2 bags without the ros2 CLI: opening and describing a bag, choosing its camera stream
and turning it into frames (bag_io), the fast paths that read MCAP chunks and PointCloud2
bytes without copies (mcap_chunks, cloud_cdr), and recording the built-in simulator into a
bag with the ground truth that scores a replay (record)."""
