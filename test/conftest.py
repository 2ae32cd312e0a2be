"""Shared pytest setup: isolate ROS 2 discovery per test process."""

import os

import pytest

# Unique DDS domain per pytest process (valid range 0-101), localhost-only discovery,
# set before anything imports rclpy. NUMBA_NUM_THREADS is deliberately left untouched.
os.environ['ROS_DOMAIN_ID'] = str(10 + os.getpid() % 90)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


@pytest.fixture
def tmp_out(tmp_path):
    """Per-test output folder."""
    return tmp_path
