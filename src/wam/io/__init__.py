"""wam.io: file formats shared by simulators and readers (no geometry, no schema).

``ros`` reads and writes ROS 2 bags and their PointCloud2 messages without a ROS installation; the
field-log simulator (:mod:`wam.datagen.field_sim`) writes them and the field-log reader
(:mod:`wam.adapters.field`) reads them.
"""

__all__: list[str] = []
