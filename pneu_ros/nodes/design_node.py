"""design_node: holds one design bundle and publishes it, transient-local, on /pneu/design.

Parameters: ``bundle_path`` (a design bundle directory written by ``pneu design``).
Action ``~/design`` (pneu_msgs/action/Design): runs the design pipeline on a rest mesh and
targets, with feedback (stage, iteration, objective, Hausdorff) and cancellation, then loads
and publishes the new bundle.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node

from pneu_msgs.action import Design as DesignAction
from pneu_msgs.msg import Design

from ..errors import InputError, PneuError
from . import qos, topics
from .parameters import check_values, non_empty, read_only
from .runner import run_node


class DesignCancelled(PneuError):
    """The action's client cancelled the design run."""


def design_message(bundle: Path) -> Design:
    """The Design message of a bundle directory's design.json."""
    path = bundle / "design.json"
    try:
        data = json.loads(path.read_text())
        msg = Design()
        msg.bundle_path = str(bundle.resolve())
        msg.chamber_names = list(data["chamber_names"])
        msg.target_names = list(data["target_names"])
        msg.pressures = [float(p) for row in data["pressures"] for p in row]
        msg.hausdorff = [float(h) for h in data.get("table1", {}).get("hausdorff", [])]
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{path}: not a design bundle ({type(exc).__name__}: {exc})") from None
    return msg


class DesignNode(Node):
    def __init__(self) -> None:
        super().__init__("design_node")
        # frame_id is read at each publication; a new design comes through the ~/design action.
        check_values(self, {"frame_id": non_empty})
        self.declare_parameter("bundle_path", "", read_only("design bundle directory"))
        self.declare_parameter("frame_id", topics.OBJECT_FRAME, ParameterDescriptor(
            description="header.frame_id of the geometry messages (the object's rest frame, m)"))
        self._publisher = self.create_publisher(Design, topics.DESIGN, qos.LATCHED)
        self._busy = threading.Lock()
        self._action = ActionServer(self, DesignAction, "~/design", execute_callback=self._execute,
                                    goal_callback=self._on_goal, cancel_callback=lambda _goal: CancelResponse.ACCEPT,
                                    callback_group=ReentrantCallbackGroup())
        bundle = self.get_parameter("bundle_path").value
        if bundle:
            self.publish_bundle(Path(bundle))

    def publish_bundle(self, bundle: Path) -> None:
        msg = design_message(bundle)
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.get_parameter("frame_id").value
        self._publisher.publish(msg)
        self.get_logger().info(f"design {msg.bundle_path}: {len(msg.chamber_names)} chamber(s), "
                               f"{len(msg.target_names)} target(s)")

    def _on_goal(self, goal: DesignAction.Goal) -> GoalResponse:
        if self._busy.locked():
            self.get_logger().warning("design goal rejected: a design is already running")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _execute(self, goal_handle: ServerGoalHandle[DesignAction.Goal, DesignAction.Result, DesignAction.Feedback]
                 ) -> DesignAction.Result:
        from ..config import load_design_config
        from ..design.pipeline import read_design_inputs, run_design_pipeline

        goal = goal_handle.request
        result = DesignAction.Result()
        feedback = DesignAction.Feedback()

        def progress(stage: str, iteration: int = 0, objective: float = float("nan"),
                     hausdorff: float = float("nan")) -> None:
            if goal_handle.is_cancel_requested:
                raise DesignCancelled("cancelled by the client")
            feedback.stage, feedback.iteration = stage, iteration
            feedback.objective, feedback.hausdorff = float(objective), float(hausdorff)
            goal_handle.publish_feedback(feedback)

        with self._busy:
            try:
                rest, faces, targets, names = read_design_inputs(goal.rest_mesh, list(goal.target_meshes),
                                                                 goal.units or "mm",
                                                                 log=lambda line: self.get_logger().info(line))
                config = load_design_config(goal.config or None, list(goal.overrides))
                if not goal.output_dir:
                    raise InputError("output_dir: empty; name the bundle directory to write")
                run_design_pipeline(rest, faces, targets, names, goal.output_dir, config, quiet=True,
                                    log=lambda line: self.get_logger().info(line), progress=progress)
                self.publish_bundle(Path(goal.output_dir))
            except DesignCancelled as exc:
                goal_handle.canceled()
                result.success, result.message = False, str(exc)
                return result
            except PneuError as exc:
                goal_handle.abort()
                result.success, result.message = False, " ".join(str(exc).split())
                self.get_logger().error(f"design: {result.message}")
                return result
        goal_handle.succeed()
        result.success, result.message = True, "designed"
        result.bundle_path = str(Path(goal.output_dir).resolve())
        return result


def main(args: list[str] | None = None) -> int:
    return run_node(DesignNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
