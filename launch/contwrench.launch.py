"""Launch the contwrench_ros graph: load_cell_sim -> wrench_estimator -> haptic_bridge.

Needs a full ROS 2 Jazzy installation (launch, launch_ros); run with
``ros2 launch contwrench_ros contwrench.launch.py [namespace:=arm1]
[use_sim_time:=true] [with_bridge:=false]``.

Each node reads its parameters from ``share/contwrench_ros/config/<node>.yaml``,
whose key ``/**`` applies them under any namespace and node name; every topic
name is relative and resolved by its node, so ``namespace`` moves the whole
graph (``ros2 node list`` then shows ``/arm1/load_cell_sim``,
``/arm1/wrench_estimator`` and ``/arm1/haptic_bridge``, one node each).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = 'contwrench_ros'


def _config(node_name: str) -> str:
    """Return the installed parameter file of ``node_name``."""
    return os.path.join(get_package_share_directory(PACKAGE), 'config', node_name + '.yaml')


def generate_launch_description() -> LaunchDescription:
    """Build the launch description (the entry point ``ros2 launch`` calls)."""
    namespace = LaunchConfiguration('namespace')
    use_sim_time = ParameterValue(LaunchConfiguration('use_sim_time'), value_type=bool)
    common = {'use_sim_time': use_sim_time}

    arguments = [
        DeclareLaunchArgument('namespace', default_value='',
                              description='Namespace for all nodes and their topics'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='Use /clock (e.g. when playing a bag)'),
        DeclareLaunchArgument('with_bridge', default_value='true',
                              description='Also start haptic_bridge'),
    ]

    load_cell_sim = Node(
        package=PACKAGE, executable='load_cell_sim', name='load_cell_sim',
        namespace=namespace, output='screen',
        parameters=[_config('load_cell_sim'), common],
    )
    wrench_estimator = Node(
        package=PACKAGE, executable='wrench_estimator', name='wrench_estimator',
        namespace=namespace, output='screen',
        parameters=[_config('wrench_estimator'), common],
    )
    haptic_bridge = Node(
        package=PACKAGE, executable='haptic_bridge', name='haptic_bridge',
        namespace=namespace, output='screen',
        parameters=[_config('haptic_bridge'), common],
        condition=IfCondition(LaunchConfiguration('with_bridge')),
    )

    return LaunchDescription(arguments + [load_cell_sim, wrench_estimator, haptic_bridge])
