"""ROS 2 launch file equivalent of the graph runner, for a system ROS 2 Jazzy install.

    ros2 launch weed_graph graph.launch.py graph:=/path/to/file.graph.yaml

It reads the same graph file (weed_graph.config validates it) and starts the
same processes with the same parameters, remaps and respawn settings. What launch
does not offer: the runner's ordered shutdown (launch stops all nodes at once) and its
give-up-then-stop after max_restarts. Not run in this workspace: launch is not on PyPI.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from weed_graph.config import load_graph


def _nodes(context):
    graph = load_graph(LaunchConfiguration('graph').perform(context))
    actions = []
    for spec in graph.nodes:
        node = Node(
            package=spec.package,
            executable=spec.executable,
            name=spec.name,
            namespace=spec.namespace or None,
            arguments=spec.arguments,
            parameters=[str(f) for f in spec.parameter_files] + ([spec.parameters] if spec.parameters else []),
            remappings=spec.remappings,
            additional_env=spec.env,
            respawn=spec.on_exit == 'restart',
            respawn_delay=spec.restart_delay,
            output='screen',
        )
        actions.append(node)
        if spec.on_exit == 'shutdown':
            actions.append(RegisterEventHandler(OnProcessExit(
                target_action=node, on_exit=[EmitEvent(event=Shutdown(reason=f'{spec.name} exited'))])))
    return actions


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument('graph', description='graph YAML file, as for `./ws graph`'),
        OpaqueFunction(function=_nodes),
    ])
