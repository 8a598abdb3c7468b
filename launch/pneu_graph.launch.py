"""The pneu_ros node graph, for a full ROS 2 install (``ros2 launch pneu_ros pneu_graph.launch.py``).

Arguments:
- ``bundle``: design bundle directory;
- ``port``: pyserial URL of the valve array;
- ``sequence``: pose sequence YAML;
- ``namespace``: the rig's namespace ("" for none). Topics and services are relative, so
  ``namespace:=rig_a`` puts them under ``/rig_a/pneu/...``, and a second launch with another
  namespace drives a second rig beside the first;
- ``params_file``: ROS 2 parameter file (default the package's config/graph.yaml, whose sections
  are keyed ``/**/NODE`` so that they apply in any namespace);
- ``use_sim_time``: every node follows ``/clock`` (a replayed bag's, or a simulator's);
- ``log_level``: debug, info, warn, error or fatal.

The valve driver is configured and activated by lifecycle events. Start the sequence with
``ros2 service call /pose_sequencer_node/start std_srvs/srv/Trigger`` (under the namespace, if
one is given) once the driver logs "ready". Without ros2launch (as in the pip-wheel set-up),
``pneu graph`` starts the same graph as processes and takes ``--namespace`` and ``--params``.
"""

from pathlib import Path

import launch.events
from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from launch_ros.parameter_descriptions import ParameterValue
from lifecycle_msgs.msg import Transition


def generate_launch_description() -> LaunchDescription:
    share = Path(get_package_share_directory("pneu_ros"))
    bundle = LaunchConfiguration("bundle")
    port = LaunchConfiguration("port")
    sequence = LaunchConfiguration("sequence")
    namespace = LaunchConfiguration("namespace")
    params_file = LaunchConfiguration("params_file")
    # A typed value: the string "false" would otherwise reach rcl as a string parameter.
    use_sim_time = {"use_sim_time": ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)}
    log_level = ["--log-level", LaunchConfiguration("log_level")]
    driver = LifecycleNode(package="pneu_ros", executable="valve_driver_node", name="valve_driver_node",
                           namespace=namespace, parameters=[params_file, use_sim_time, {"port": port}],
                           ros_arguments=log_level)
    return LaunchDescription([
        DeclareLaunchArgument("bundle", default_value="", description="design bundle directory"),
        DeclareLaunchArgument("port", default_value="", description="pyserial URL of the valve array"),
        DeclareLaunchArgument("sequence", default_value="", description="pose sequence YAML"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of the rig's nodes, topics and services"),
        DeclareLaunchArgument("params_file", default_value=str(share / "config" / "graph.yaml"),
                              description="ROS 2 parameter file of the four nodes"),
        DeclareLaunchArgument("use_sim_time", default_value="false", choices=["true", "false"],
                              description="follow /clock instead of the wall clock"),
        DeclareLaunchArgument("log_level", default_value="info", choices=["debug", "info", "warn", "error", "fatal"],
                              description="log level of every node"),
        Node(package="pneu_ros", executable="design_node", name="design_node", namespace=namespace,
             parameters=[params_file, use_sim_time, {"bundle_path": bundle}], ros_arguments=log_level),
        Node(package="pneu_ros", executable="simulation_node", name="simulation_node", namespace=namespace,
             parameters=[params_file, use_sim_time, {"bundle_path": bundle}], ros_arguments=log_level),
        Node(package="pneu_ros", executable="pose_sequencer_node", name="pose_sequencer_node", namespace=namespace,
             parameters=[params_file, use_sim_time, {"sequence_file": sequence}], ros_arguments=log_level),
        driver,
        # The valve driver is a lifecycle node: configure (open the port, HELLO), then activate.
        EmitEvent(event=ChangeState(lifecycle_node_matcher=launch.events.matches_action(driver),
                                    transition_id=Transition.TRANSITION_CONFIGURE)),
        # Activate once, when configuring ends. Naming the start state matters: ~/estop and an
        # external deactivate also end in inactive (deactivating -> inactive), and a handler
        # on the goal state alone would re-activate the driver after an e-stop.
        RegisterEventHandler(OnStateTransition(
            target_lifecycle_node=driver, start_state="configuring", goal_state="inactive",
            entities=[EmitEvent(event=ChangeState(lifecycle_node_matcher=launch.events.matches_action(driver),
                                                  transition_id=Transition.TRANSITION_ACTIVATE))])),
    ])
