"""``astar_planner_node``: A* paths on the latest ``map``, and the paper's metrics on request.

Subscribes ``map`` and ``ground_truth_map`` (transient_local: starting late is fine). Service
``plan_path`` (nav_msgs/srv/GetPlan; an empty plan on failure; ``tolerance`` as navfn's: a
blocked or unreachable goal is replaced by the nearest reachable free cell within it) publishes
the path on ``plan`` (nav_msgs/Path) and its metrics on ``plan_metrics``
(diagnostic_msgs/DiagnosticArray: length_m, safety_alpha, min_clearance_m (the true clearance),
unsafe (clearance below robot_radius: WARN), planning_time_ms, expansions; ERROR on failure;
error_code is always the number of Nav2's ComputePathToPose, error_name its name; rejected_maps:
maps refused so far). A map no grid can be (data not width x height, a resolution, origin or
extent that is not finite or not representable) is refused when it arrives, logged once per
kind of problem; the previous map stays in use. Service
``evaluate`` (std_srvs/Trigger) plans the world's 30 start/goal pairs on the current map and
answers JSON: fitness, sum_length_m, sum_alpha, found, collisions, unsafe_paths,
min_clearance_m, paths (per pair: its metrics, its world ``points`` and the indices of its
``unsafe_points``, whose true clearance is below robot_radius) and more.
"""
from __future__ import annotations

import json

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
from nav_msgs.srv import GetPlan
from rclpy.node import Node
from std_srvs.srv import Trigger

from sonar_fusion_common.errors import SonarFusionError
from sonar_fusion_common.extent import window
from sonar_fusion_common.geometry import from_float32, grid_problem, yaw_to_quaternion
from sonar_fusion_common.params import Param, declare_all
from sonar_fusion_common.ros_messages import MAP_QOS, grid_values
from sonar_fusion_common.runner import run_node
from sonar_fusion_common.world import World, load_world

from ..astar import MAX_PLANNER_CELLS, GridPlanner, PlannerConfig
from ..errors import PlanError, PlanningError
from ..metrics import TrueMapDistances, evaluate_map, path_metrics, unsafe_points


def map_problem(msg: OccupancyGrid) -> tuple[str, str] | None:
    """Why an OccupancyGrid cannot be planned on, as (kind, one-line reason), or None: no cells,
    data not width x height values, a resolution, origin or extent no grid can have (see
    :func:`grid_problem`), or more cells than the planner can index."""
    info = msg.info
    problem = grid_problem(info.width, info.height, from_float32(info.resolution), info.origin.position.x,
                           info.origin.position.y)
    if problem is not None:
        return problem
    if len(msg.data) != info.width * info.height:
        return 'data', f'data holds {len(msg.data)} values for {info.width} x {info.height} cells'
    if info.width * info.height > MAX_PLANNER_CELLS:
        return 'size', f'{info.width} x {info.height} cells are more than the planner can index ({MAX_PLANNER_CELLS})'
    return None


def map_to_probability(values: np.ndarray) -> np.ndarray:
    """OccupancyGrid values -> probabilities in [0, 1], NaN for unknown (-1)."""
    prob = values.astype(np.float64) / 100.0
    prob[values < 0] = np.nan
    return prob


_PLANNER = PlannerConfig()
PARAMETERS = (
    Param('world', 'lab', 'world whose start/goal pairs evaluate plans (and true map fallback)'),
    Param('lethal_threshold', _PLANNER.lethal_threshold, 'map value from which a cell is blocked', lo=1e-6, hi=1.0),
    Param('cost_weight', _PLANNER.cost_weight, 'w in cost = length (1 + w p)', lo=0.0, hi=1e6),
    Param('robot_radius', _PLANNER.robot_radius, 'inflation radius (m)', lo=0.0, hi=100.0),
    Param('allow_unknown', _PLANNER.allow_unknown, 'plan through unknown cells'),
    Param('unknown_fitness_value', 0.5,
          "map value of never-seen (-1) cells for the fitness: the rule's start (0.5 bayes / dempster_shafer, "
          '1.0 fuzzy maps, eq. 7)', lo=0.0, hi=1.0),
)


class AstarPlannerNode(Node):
    """Thin ROS shell around :class:`astar_planner.astar.GridPlanner` and the metrics."""

    def __init__(self) -> None:
        super().__init__('astar_planner_node')
        p = declare_all(self, PARAMETERS)
        self.config = PlannerConfig(lethal_threshold=p['lethal_threshold'], cost_weight=p['cost_weight'],
                                    robot_radius=p['robot_radius'], allow_unknown=p['allow_unknown'])
        self.unknown_value = p['unknown_fitness_value']
        self.world: World = load_world(p['world'])
        self.truth = TrueMapDistances(self.world)
        self.map_msg: OccupancyGrid | None = None
        self.planner: GridPlanner | None = None
        self._stale: GridPlanner | None = None     # the planner of an older map, until a new one is built
        self.rejected_maps = 0
        self._warned: set[tuple[str, str]] = set()
        self.create_subscription(OccupancyGrid, 'map', self._on_map, MAP_QOS)
        self.create_subscription(OccupancyGrid, 'ground_truth_map', self._on_truth, MAP_QOS)
        self.plan_pub = self.create_publisher(Path, 'plan', 10)
        self.metrics_pub = self.create_publisher(DiagnosticArray, 'plan_metrics', 10)
        self.create_service(GetPlan, 'plan_path', self._on_plan)
        self.create_service(Trigger, 'evaluate', self._on_evaluate)
        self.get_logger().info(f'world "{self.world.name}" ({len(self.world.pairs)} pairs), lethal '
                               f'{self.config.lethal_threshold}, robot radius {self.config.robot_radius} m')

    def _checked(self, topic: str, msg: OccupancyGrid):
        """(values, geometry) of an OccupancyGrid a planner can use; None if it is refused (its
        size, data length, resolution, origin or extent: logged once per topic and kind of
        problem, counted in rejected_maps)."""
        problem = map_problem(msg)
        if problem is None:
            try:
                return grid_values(msg)
            except ValueError as exc:        # what map_problem does not foresee
                problem = ('other', ' '.join(str(exc).split()))
        kind, text = problem
        self.rejected_maps += 1
        if (topic, kind) not in self._warned:
            self._warned.add((topic, kind))
            self.get_logger().error(f'ignoring a malformed OccupancyGrid on {topic}: {text} (such maps are '
                                    'ignored from now on without a word, counted as rejected_maps in plan_metrics)')
        return None

    def _on_map(self, msg: OccupancyGrid) -> None:
        if self._checked('map', msg) is None:
            return
        self.map_msg = msg
        self._stale, self.planner = self.planner or self._stale, None   # rebuilt on the next request

    def _on_truth(self, msg: OccupancyGrid) -> None:
        checked = self._checked('ground_truth_map', msg)
        if checked is None:
            return
        values, geometry = checked
        known = values >= 0
        self.world = World(self.world.name, geometry, (values >= 50) | ~known, known, pairs=self.world.pairs)
        self.truth = TrueMapDistances(self.world)

    def _planner(self) -> GridPlanner | None:
        if self.planner is None and self.map_msg is not None:
            values, g = grid_values(self.map_msg)
            try:
                self.planner = GridPlanner(map_to_probability(values), g.resolution, (g.origin_x, g.origin_y),
                                           self.config, reuse=self._stale)    # the older map's buffers, if they fit
            except (ValueError, MemoryError) as exc:     # a map _checked let through: refused now, never fatal
                self.map_msg, self.rejected_maps = None, self.rejected_maps + 1
                self.get_logger().error(f'cannot plan on the map: {" ".join(str(exc).split()) or type(exc).__name__}')
            self._stale = None
        return self.planner

    def _no_map(self) -> str:
        """Why there is no map to plan on."""
        return f'no usable map received yet ({self.rejected_maps} refused)' if self.rejected_maps else \
            'no map received yet'

    def _on_plan(self, request: GetPlan.Request, response: GetPlan.Response) -> GetPlan.Response:
        frame = self.map_msg.header.frame_id if self.map_msg else 'map'
        response.plan.header.frame_id = frame
        response.plan.header.stamp = self.get_clock().now().to_msg()
        planner = self._planner()
        start = (request.start.pose.position.x, request.start.pose.position.y)
        goal = (request.goal.pose.position.x, request.goal.pose.position.y)
        status = DiagnosticStatus(name=f'{self.get_fully_qualified_name()}: plan', hardware_id='astar_planner')
        frames = {request.start.header.frame_id, request.goal.header.frame_id} - {''}
        try:
            if planner is None:
                raise PlanningError(PlanError.UNKNOWN, self._no_map())
            if frames - {frame}:
                raise PlanningError(PlanError.TF_ERROR, f'start/goal are in frame {", ".join(sorted(frames))}, the '
                                                        f'map is in {frame} (no TF here to transform them)')
            if not all(map(np.isfinite, start)):
                raise PlanningError(PlanError.START_OUTSIDE_MAP, f'start {start} is not a finite point')
            if not all(map(np.isfinite, goal)):
                raise PlanningError(PlanError.GOAL_OUTSIDE_MAP, f'goal {goal} is not a finite point')
            tolerance = float(request.tolerance) if np.isfinite(request.tolerance) and request.tolerance > 0 else 0.0
            plan = planner.plan(start, goal, tolerance)
        except PlanningError as exc:
            status.level, status.message = DiagnosticStatus.ERROR, str(exc)   # 'NAME: what'
            status.values = [KeyValue(key='error_code', value=str(int(exc.code))),
                             KeyValue(key='error_name', value=exc.code.name)]
        else:
            response.plan.poses = self._poses(plan.points, frame, response.plan.header.stamp)
            metrics = path_metrics(plan, self.truth, robot_radius=self.config.robot_radius)
            status.level, status.message = DiagnosticStatus.OK, f'path of {metrics.length_m:.2f} m'
            status.values = [KeyValue(key=k, value=f'{v:.6g}') for k, v in (
                ('length_m', metrics.length_m), ('safety_alpha', metrics.alpha),
                ('min_clearance_m', metrics.min_clearance_m), ('planning_time_ms', plan.time_s * 1e3),
                ('expansions', plan.expansions), ('cost', plan.cost), ('collisions', metrics.collisions))]
            status.values += [KeyValue(key='unsafe', value=str(metrics.unsafe).lower()),
                              KeyValue(key='robot_radius_m', value=f'{self.config.robot_radius:.6g}'),
                              KeyValue(key='error_code', value=str(int(PlanError.NONE))),
                              KeyValue(key='error_name', value=PlanError.NONE.name)]
            if metrics.unsafe:
                status.level = DiagnosticStatus.WARN
                status.message += (f', unsafe: {metrics.min_clearance_m:.2f} m from a true obstacle (robot radius '
                                   f'{self.config.robot_radius} m)')
        status.values = [*status.values, KeyValue(key='rejected_maps', value=str(self.rejected_maps))]
        self.plan_pub.publish(response.plan)
        diag = DiagnosticArray(status=[status])
        diag.header.stamp = response.plan.header.stamp
        self.metrics_pub.publish(diag)
        return response

    @staticmethod
    def _poses(points: np.ndarray, frame: str, stamp) -> list[PoseStamped]:
        poses = []
        for i, (x, y) in enumerate(points):
            nxt = points[min(i + 1, len(points) - 1)] if len(points) > 1 else points[i]
            prv = points[max(i - 1, 0)]
            yaw = float(np.arctan2(nxt[1] - prv[1], nxt[0] - prv[0])) if len(points) > 1 else 0.0
            p = PoseStamped()
            p.header.frame_id = frame
            p.header.stamp = stamp
            p.pose.position.x, p.pose.position.y = float(x), float(y)
            q = yaw_to_quaternion(yaw)
            o = p.pose.orientation
            o.x, o.y, o.z, o.w = q
            poses.append(p)
        return poses

    def _on_evaluate(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.map_msg is None:
            response.success, response.message = False, json.dumps({'error': self._no_map(),
                                                                     'rejected_maps': self.rejected_maps})
            return response
        values, g = grid_values(self.map_msg)
        if g != self.world.geometry:
            # a map that grew (or was sized) otherwise: judged on the true map's window of it
            try:
                values = window(values, g, self.world.geometry, fill=-1)
            except ValueError as exc:
                response.success = False
                response.message = json.dumps({'error': f'the map cannot be compared with the true map: {exc}'})
                return response
        prob = map_to_probability(values)
        unknown = np.isnan(prob)
        ev = evaluate_map(np.where(unknown, self.unknown_value, prob), self.world, config=self.config, truth=self.truth,
                          unknown=unknown)
        paths = [None if path is None or plan is None else path | {
            'points': np.round(plan.points, 3).tolist(),
            'unsafe_points': np.flatnonzero(unsafe_points(plan.points, self.truth, self.config.robot_radius)).tolist()}
            for path, plan in zip(ev.paths(), ev.plans, strict=True)]
        doc = ev.as_dict() | {'errors': ev.errors, 'world': self.world.name, 'paths': paths,
                              'rejected_maps': self.rejected_maps}
        response.success, response.message = True, json.dumps(doc)
        return response


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run astar_planner astar_planner_node``."""
    run_node(AstarPlannerNode, 'astar_planner_node', args, (ValueError, OSError, SonarFusionError))
