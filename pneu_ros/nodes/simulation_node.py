"""simulation_node: predicts the object's shape for commanded chamber pressures.

Parameters: ``bundle_path`` ('' waits for ``pneu/design``), ``frame_id``, ``curve_samples``,
``hausdorff_samples``, ``marker_full_scale``. Subscribes ``pneu/chamber_pressures``; publishes
``pneu/predicted_surface`` and, for RViz or Foxglove, the same surface as a
``visualization_msgs/Marker`` on ``pneu/predicted_surface_marker`` (see :func:`marker_message`
for what its colours mean). Services ``~/simulate`` (pressures in, volumes and shape out)
and ``~/get_volume_curves`` (each chamber's V(p), for the valve driver).

Solves run on a worker thread and only the newest commanded pressures are solved, so a fast
pose sequence never queues up FEM work.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from geometry_msgs.msg import Point
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from shape_msgs.msg import Mesh, MeshTriangle
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker

from pneu_msgs.msg import ChamberPressures, Design, PredictedSurface, VolumeCurve
from pneu_msgs.srv import GetVolumeCurves, Simulate

from ..errors import PneuError
from ..optimize.bundle import load_design_bundle
from ..optimize.distance_colours import DEFAULT_FULL_SCALE, NO_TARGET_COLOUR, surface_marker_arrays
from ..optimize.predict import Prediction, ShapePredictor
from . import qos, topics
from .parameters import check_values, non_empty, read_only
from .runner import run_node

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time

# How long the exit path waits for a running solve; below `pneu graph`'s 10 s before it kills a node.
EXIT_JOIN_S = 8.0


def mesh_message(vertices: np.ndarray, faces: np.ndarray) -> Mesh:
    """shape_msgs/Mesh of a triangle surface (vertices in m)."""
    mesh = Mesh()
    mesh.vertices = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in vertices]
    mesh.triangles = [MeshTriangle(vertex_indices=[int(a), int(b), int(c)]) for a, b, c in faces]
    return mesh


def marker_message(points: np.ndarray, colours: np.ndarray, frame_id: str, stamp: Time) -> Marker:
    """The predicted surface as a TRIANGLE_LIST Marker that RViz and Foxglove draw as it is.

    ``points (3f, 3)`` m, three per triangle, and ``colours (3f, 4)`` RGBA, one per point (see
    :func:`pneu_ros.optimize.distance_colours.surface_marker_arrays`): blue where the predicted
    surface lies on the commanded target's surface, shading through purple to red at
    ``marker_full_scale`` metres away and beyond; uniform grey when no target was commanded (the
    rest pose). Identity pose and unit scale, so the points are in ``frame_id`` as they are; one
    namespace and id, so each marker replaces the last one, and no lifetime (it stays until then).
    """
    marker = Marker()
    marker.header.frame_id = frame_id
    marker.header.stamp = stamp
    marker.ns = "predicted_surface"
    marker.id = 0
    marker.type = Marker.TRIANGLE_LIST
    marker.action = Marker.ADD
    marker.pose.orientation.w = 1.0
    marker.scale.x = marker.scale.y = marker.scale.z = 1.0
    # Used by viewers that ignore per-vertex colours; the per-point colours override it.
    marker.color = ColorRGBA(r=NO_TARGET_COLOUR[0], g=NO_TARGET_COLOUR[1], b=NO_TARGET_COLOUR[2], a=1.0)
    marker.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in points]
    marker.colors = [ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a)) for r, g, b, a in colours]
    return marker


class SimulationNode(Node):
    def __init__(self) -> None:
        super().__init__("simulation_node")
        # bundle_path is read once; the others when used: frame_id and marker_full_scale at each
        # prediction, curve_samples at each sweep, hausdorff_samples at the next design.
        check_values(self, {"frame_id": non_empty})
        self.declare_parameter("bundle_path", "", read_only("design bundle directory ('' waits for pneu/design)"))
        self.declare_parameter("frame_id", topics.OBJECT_FRAME, ParameterDescriptor(
            description="header.frame_id of the geometry messages (the object's rest frame, m)"))
        self.declare_parameter("curve_samples", 9, ParameterDescriptor(
            description="pressures per V(p) curve", integer_range=[IntegerRange(from_value=2, to_value=200)]))
        self.declare_parameter("hausdorff_samples", 4000, ParameterDescriptor(
            description="surface samples for the mismatch",
            integer_range=[IntegerRange(from_value=100, to_value=200000)]))
        self.declare_parameter("marker_full_scale", DEFAULT_FULL_SCALE, ParameterDescriptor(
            description="distance (m) of the predicted surface from the commanded target drawn red in the marker; "
                        "blue is on the target",
            floating_point_range=[FloatingPointRange(from_value=1e-6, to_value=1.0)]))
        self._predictor: ShapePredictor | None = None
        self._design_lock = threading.Lock()
        self._curves: list[VolumeCurve] | None = None
        self._curves_samples = 0
        self._wake = threading.Condition()
        self._latest: ChamberPressures | None = None
        self._stopping = False
        self._surface_pub = self.create_publisher(PredictedSurface, topics.PREDICTED_SURFACE, qos.STATE)
        self._marker_pub = self.create_publisher(Marker, topics.PREDICTED_SURFACE_MARKER, qos.STATE)
        services = MutuallyExclusiveCallbackGroup()
        self.create_service(Simulate, "~/simulate", self._srv_simulate, callback_group=services)
        self.create_service(GetVolumeCurves, "~/get_volume_curves", self._srv_curves, callback_group=services)
        self.create_subscription(ChamberPressures, topics.CHAMBER_PRESSURES, self._on_pressures, qos.COMMANDS)
        self.create_subscription(Design, topics.DESIGN, self._on_design, qos.LATCHED)
        bundle = self.get_parameter("bundle_path").value
        if bundle:
            self._load(bundle)
        self._worker = threading.Thread(target=self._work, name="simulation", daemon=True)
        self._worker.start()

    def _load(self, path: str) -> None:
        bundle = load_design_bundle(Path(path))
        predictor = ShapePredictor(bundle, hausdorff_samples=self.get_parameter("hausdorff_samples").value)
        with self._design_lock:  # the services never mix one design's predictor with another's curves
            self._predictor = predictor
            self._curves = None
        self.get_logger().info(f"design {path}: {bundle.mesh.n_tets} tets, {len(bundle.chamber_faces)} chamber(s)")

    def _on_design(self, msg: Design) -> None:
        current = self._predictor.bundle.path.resolve() if self._predictor else None
        if msg.bundle_path and (current is None or Path(msg.bundle_path).resolve() != current):
            try:
                self._load(msg.bundle_path)
            except PneuError as exc:
                self.get_logger().error(f"design: {exc}")

    def _on_pressures(self, msg: ChamberPressures) -> None:
        with self._wake:
            self._latest = msg
            self._wake.notify()

    def _work(self) -> None:
        while True:
            with self._wake:
                while self._latest is None and not self._stopping:
                    self._wake.wait()
                msg = self._latest
                if self._stopping or msg is None:  # after the wait, None only when stopping
                    return
                self._latest = None
            if self._predictor is None:
                self.get_logger().warning("pressures received before a design was loaded", throttle_duration_sec=5.0)
                continue
            predictor = self._predictor
            try:
                prediction = predictor.predict(list(msg.pressures))
                if self._stopping:  # the node is being destroyed: its publishers may be gone
                    return
                surface = self._surface_message(predictor, prediction)
                self._surface_pub.publish(surface)
                self._marker_pub.publish(self._marker_message(predictor, prediction, msg.target_index, surface))
            except PneuError as exc:
                self.get_logger().error(f"simulate {list(msg.pressures)} Pa: {exc}")
            except Exception as exc:  # noqa: BLE001 - the worker must outlive one failed solve
                self.get_logger().error(f"simulate {list(msg.pressures)} Pa failed: {type(exc).__name__}: {exc}")

    def _surface_message(self, predictor: ShapePredictor, prediction: Prediction) -> PredictedSurface:
        out = PredictedSurface()
        out.header.stamp = self.get_clock().now().to_msg()
        out.header.frame_id = self.get_parameter("frame_id").value
        out.mesh = mesh_message(prediction.vertices, predictor.bundle.outer_faces)
        out.chamber_pressures = prediction.pressures.tolist()
        out.chamber_volumes = prediction.chamber_volumes.tolist()
        out.nearest_target = prediction.nearest_target
        out.mismatch = float(prediction.mismatch)
        out.converged = prediction.converged
        return out

    def _marker_message(self, predictor: ShapePredictor, prediction: Prediction, target_index: int,
                        surface: PredictedSurface) -> Marker:
        """The marker of ``surface``: its frame and stamp, coloured by distance to the commanded target."""
        targets = predictor.bundle.targets
        target = None
        if 0 <= target_index < len(targets):
            target = targets[target_index]
        elif target_index >= 0:
            self.get_logger().warning(f"chamber pressures name target {target_index}, the design has "
                                      f"{len(targets)}: marker drawn without distances", throttle_duration_sec=5.0)
        points, colours = surface_marker_arrays(prediction.vertices, predictor.bundle.outer_faces, target,
                                                self.get_parameter("marker_full_scale").value)
        return marker_message(points, colours, surface.header.frame_id, surface.header.stamp)

    def _srv_simulate(self, request: Simulate.Request, response: Simulate.Response) -> Simulate.Response:
        predictor = self._predictor
        if predictor is None:
            response.success, response.message = False, "no design loaded"
            return response
        try:
            prediction = predictor.predict(list(request.pressures))
        except PneuError as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success = prediction.converged
        response.message = "converged" if prediction.converged else "equilibrium did not converge"
        response.chamber_volumes = prediction.chamber_volumes.tolist()
        response.mesh = mesh_message(prediction.vertices, predictor.bundle.outer_faces)
        response.nearest_target = prediction.nearest_target
        response.mismatch = float(prediction.mismatch)
        return response

    def _srv_curves(self, request: GetVolumeCurves.Request, response: GetVolumeCurves.Response
                    ) -> GetVolumeCurves.Response:
        with self._design_lock:
            predictor, cached, cached_samples = self._predictor, self._curves, self._curves_samples
        if predictor is None:
            response.success, response.message = False, "no design loaded"
            return response
        samples = request.samples or self.get_parameter("curve_samples").value
        try:
            curves = cached
            if curves is None or cached_samples != samples:
                swept = predictor.volume_curves(samples)
                curves = [VolumeCurve(chamber_name=name, pressures=p.tolist(), volumes=v.tolist())
                          for name, (p, v) in zip(predictor.bundle.chamber_names, swept, strict=True)]
                self.get_logger().info(f"V(p) curves: {predictor.curves_note}")
                with self._design_lock:
                    if self._predictor is predictor:  # a design that arrived meanwhile has its own curves
                        self._curves, self._curves_samples = curves, samples
        except PneuError as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success, response.message, response.curves = True, "ok", curves
        return response

    def on_process_exit(self) -> None:
        """Stop the worker and wait for the solve it may be in (up to ``EXIT_JOIN_S``).

        The node's publishers are destroyed next, and a daemon thread still inside native code
        (a sparse solve, a DDS publish) when the interpreter finalizes is torn down mid-call;
        so the worker is stopped first, and a solve that finishes meanwhile publishes nothing.
        """
        with self._wake:
            self._stopping = True
            self._wake.notify()
        self._worker.join(EXIT_JOIN_S)
        if self._worker.is_alive():
            self.get_logger().warning(f"exit: a solve still running after {EXIT_JOIN_S:.0f} s; not waiting for it")


def main(args: list[str] | None = None) -> int:
    return run_node(SimulationNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
