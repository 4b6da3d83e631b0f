"""ROS 2 bags (``bag``: reader, writer, time stamps) and PointCloud2 messages (``pointcloud2``)."""

__all__: list[str] = []
