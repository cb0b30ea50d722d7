"""Thin rclpy nodes: each declares its parameters, converts messages and calls the pure core."""
