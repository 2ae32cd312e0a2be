"""The paper's scenario on top of the FE core: eye mesh, keratome, IOP, outputs. No ROS."""
