"""Launch the simulator, one mapper and the planner: ros2 launch sonar_fusion_experiments sonar_fusion.launch.py.

Arguments: fusion_rule (fuzzy_max | fuzzy_dombi | bayes | dempster_shafer), world (lab | hospital |
map YAML), echo_model (cone | axis; cone, as the nodes' own defaults: the three started
with plain ros2 run give this file's map). Written to the launch_ros documentation; launch is not on
PyPI, so it runs on a full ROS 2 install.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from fusion_mapper.rules import RULES
from sonar_fusion_experiments.echo_models import AXIS_FOV_SCALE


def generate_launch_description() -> LaunchDescription:
    rule = LaunchConfiguration('fusion_rule')
    world = LaunchConfiguration('world')
    echo = LaunchConfiguration('echo_model')
    config = lambda pkg, name: PathJoinSubstitution([FindPackageShare(pkg), 'config', name])  # noqa: E731
    # one node ending (a bad world, a bad parameter: one line and exit status 2) ends the launch,
    # rather than leaving the others running on a graph that no longer makes sense
    stop = lambda name: Shutdown(reason=f'{name} ended')  # noqa: E731
    return LaunchDescription([
        DeclareLaunchArgument('fusion_rule', default_value='bayes', choices=RULES,
                              description='fusion rule of the mapper'),
        DeclareLaunchArgument('world', default_value='lab', description='lab | hospital | path to a map YAML'),
        DeclareLaunchArgument('echo_model', default_value='cone', choices=['cone', 'axis'],
                              description="the simulator's echo model: cone (a real sonar; the nodes' defaults) "
                                          "or axis (the paper's Table 1)"),
        Node(package='sonar_sim', executable='sonar_sim_node', name='sonar_sim_node', output='screen',
             on_exit=stop('sonar_sim_node'),
             parameters=[config('sonar_sim', 'sim.yaml'), {'world': world, 'echo_model': echo}]),
        Node(package='fusion_mapper', executable='fusion_mapper_node', name='fusion_mapper_node',
             output='screen', on_exit=stop('fusion_mapper_node'),
             parameters=[config('fusion_mapper', 'mapper.yaml'), {
                 'fusion_rule': rule,
                 # a reading of the axis echo model says nothing about the cone's sides
                 # (sonar_fusion_experiments.echo_models): no clearing on silence, the model's cone cut to 0.3
                 'clear_on_max_reading': PythonExpression(["'", echo, "' != 'axis'"]),
                 'clear_footprint': PythonExpression(["'", echo, "' != 'axis'"]),
                 'fov_scale': PythonExpression([f"{AXIS_FOV_SCALE} if '", echo, "' == 'axis' else 1.0"])}]),
        Node(package='astar_planner', executable='astar_planner_node', name='astar_planner_node',
             output='screen', on_exit=stop('astar_planner_node'),
             parameters=[config('astar_planner', 'planner.yaml'), {'world': world}]),
    ])
