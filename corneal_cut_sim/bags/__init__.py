"""rosbag2 bags of commanded keratome insertions and the replay harness.

* :mod:`trajectory`: commanded pose trajectories (approach, insertion, hold, retract), pure numpy;
* :mod:`writer`: `make-bags`, PoseStamped + /clock into rosbag2 with `rosbags` (no rclpy);
* :mod:`qos`: the interface table's QoS as a bag's offered_qos_profiles and back;
* :mod:`contents`: one topic of a bag in any form rosbag2 or a crashed recorder leaves (split,
  compressed, metadata v4-v9, no metadata.yaml, an mcap without summary or footer);
* :mod:`reading`: a bag's poses, with clear errors for a missing topic or an unreadable file;
* :mod:`replay`: the harness, which publishes a bag through the node over DDS (rclpy) and
  records what the node answers.

Imports go one way: bags may import scenario and analysis, never the reverse.
"""
