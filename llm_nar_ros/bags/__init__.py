"""rosbag2 files without rosbag2 (it is not installable here): the `rosbags` library reads and writes the
same directories (metadata.yaml + MCAP or sqlite3) that `ros2 bag` does. No rclpy in this package."""
