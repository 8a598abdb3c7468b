"""The pneu_ros node graph, for a full ROS 2 install (``ros2 launch pneu_ros pneu_graph.launch.py``).

Arguments: ``bundle`` (design bundle directory), ``port`` (pyserial URL of the valve array),
``sequence`` (pose sequence YAML). Parameters default to config/graph.yaml; the valve driver
is configured and activated by lifecycle events. Start the sequence with
``ros2 service call /pose_sequencer_node/start std_srvs/srv/Trigger`` once the driver logs
"ready". Without ros2launch
(as in the pip-wheel set-up), ``pneu graph`` starts the same graph as processes.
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
from lifecycle_msgs.msg import Transition


def generate_launch_description() -> LaunchDescription:
    share = Path(get_package_share_directory("pneu_ros"))
    graph_params = str(share / "config" / "graph.yaml")
    bundle = LaunchConfiguration("bundle")
    port = LaunchConfiguration("port")
    sequence = LaunchConfiguration("sequence")
    driver = LifecycleNode(package="pneu_ros", executable="valve_driver_node", name="valve_driver_node",
                           namespace="", parameters=[graph_params, {"port": port}])
    return LaunchDescription([
        DeclareLaunchArgument("bundle", default_value="", description="design bundle directory"),
        DeclareLaunchArgument("port", default_value="", description="pyserial URL of the valve array"),
        DeclareLaunchArgument("sequence", default_value="", description="pose sequence YAML"),
        Node(package="pneu_ros", executable="design_node", name="design_node",
             parameters=[graph_params, {"bundle_path": bundle}]),
        Node(package="pneu_ros", executable="simulation_node", name="simulation_node",
             parameters=[graph_params, {"bundle_path": bundle}]),
        Node(package="pneu_ros", executable="pose_sequencer_node", name="pose_sequencer_node",
             parameters=[graph_params, {"sequence_file": sequence}]),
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
