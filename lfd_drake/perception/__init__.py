"""Perception: RGBD -> point cloud -> segmented object -> pose -> features."""
