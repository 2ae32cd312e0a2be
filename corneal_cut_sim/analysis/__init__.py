"""Analysis of force curves (simulated or measured). numpy only; no ROS, no FE."""
