"""The ``ros2`` output profile: ROS 2 messages in CDR (:mod:`.encoder`, :mod:`.cdr`), their
definitions (:mod:`.msgdefs`, ``msg/``), NCLT's axes in REP 103 terms (:mod:`.frames`), and the
rosbag2 folder around the MCAP (:mod:`.bag`)."""
