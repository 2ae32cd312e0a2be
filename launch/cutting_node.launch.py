"""Launch the corneal_cut_sim cutting node.

Arguments: ``namespace`` (default none), ``params_file`` (default the package's
config/cutting_node.yaml), ``use_sim_time`` (default false; true for bag replay on /clock),
``lifecycle`` (default false; true starts the managed node, unconfigured, for a lifecycle
manager to configure and activate).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description():
    default_params = os.path.join(
        get_package_share_directory('corneal_cut_sim'), 'config', 'cutting_node.yaml'
    )
    use_sim_time = LaunchConfiguration('use_sim_time')
    lifecycle = LaunchConfiguration('lifecycle')
    parameters = [
        LaunchConfiguration('params_file'),
        {'use_sim_time': ParameterValue(use_sim_time, value_type=bool)},
    ]

    return LaunchDescription([
        DeclareLaunchArgument(
            'namespace',
            default_value='',
            description='Namespace of the node and of its relative names',
        ),
        DeclareLaunchArgument(
            'params_file',
            default_value=default_params,
            description='ROS 2 parameter file of the node',
        ),
        DeclareLaunchArgument(
            'use_sim_time',
            default_value='false',
            description='Use /clock (simulation/bag time) instead of the wall clock',
        ),
        DeclareLaunchArgument(
            'lifecycle',
            default_value='false',
            description='Start the managed (lifecycle) node, unconfigured',
        ),
        Node(
            package='corneal_cut_sim',
            executable='cutting_node',
            name='cutting_node',
            namespace=LaunchConfiguration('namespace'),
            parameters=parameters,
            output='screen',
            condition=UnlessCondition(lifecycle),
        ),
        Node(
            package='corneal_cut_sim',
            executable='cutting_lifecycle_node',
            name='cutting_node',
            namespace=LaunchConfiguration('namespace'),
            parameters=parameters,
            output='screen',
            condition=IfCondition(lifecycle),
        ),
    ])
