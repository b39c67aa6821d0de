"""The real CRS-A255 under `ros2 launch`: the servo chain next to your camera driver (docs/real_robot.md).

    ros2 launch socovs_ros socovs_real.launch.py image_topic:=/camera/image_raw \\
        camera_info_topic:=/camera/camera_info hand_eye_file:=$HOME/hand_eye.yaml

Starts robot_state_publisher (the URDF), optionally ros2_control (controller_manager with the URDF's
<ros2_control> section and config/ros2_control/crs_a255_controllers.yaml, then the spawners of
joint_state_broadcaster and forward_velocity_controller), feature_tracker, visual_servo_controller
and command_watchdog. The controller publishes its joint velocities on visual_servo_controller/commands;
command_watchdog forwards them to forward_velocity_controller/commands while they are fresh and sane,
and sends zeros otherwise (the JointGroupVelocityController has no timeout of its own). Every node gets
the parameters file, then the hand-eye file, then target_file and use_sim_time, merged per node
(socovs_ros.tools.launch_parameters), so a `namespace` applies to all of them. Nothing moves before
`ros2 service call <namespace>/visual_servo_controller/enable std_srvs/srv/SetBool "{data: true}"`
unless start_enabled:=true.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from socovs_ros.tools.launch_parameters import schema_argument

#: the fake hardware of the URDF's <ros2_control> section, replaced by `hardware_plugin`
MOCK_PLUGIN = '<plugin>mock_components/GenericSystem</plugin>'
ARGUMENTS = (
    ('namespace', '', 'namespace of every node and topic'),
    ('use_sim_time', 'false', 'true when replaying a bag with --clock (then /clock is the time)'),
    ('image_topic', '/camera/image_raw', "the camera driver's raw image (sensor_msgs/Image)"),
    ('camera_info_topic', '/camera/camera_info', "the camera driver's CameraInfo"),
    ('params_file', '', "parameters of the nodes ('': config/crs_a255.yaml)"),
    ('hand_eye_file', '', "socovs-calibrate's hand_eye.yaml ('': the placeholder of params_file)"),
    schema_argument('visual_servo_controller', 'target_file', 'crs_a255_dots'),
    schema_argument('visual_servo_controller', 'start_enabled'),
    ('urdf_file', '', "the arm's URDF ('': config/robots/crs_a255.urdf)"),
    ('ros2_control', 'true', 'start controller_manager and the two controllers (false: your own bring-up)'),
    ('hardware_plugin', 'mock_components/GenericSystem', "ros2_control hardware plugin: your A255 driver's"),
    ('servo', 'true', 'start the tracker, the controller and the watchdog (false: the arm only, e.g. for '
     'socovs-calibrate online)'),
    schema_argument('feature_tracker', 'debug_image'),
)


def _true(context, name: str) -> bool:
    return LaunchConfiguration(name).perform(context).lower() in ('true', '1')


def nodes(context):
    from socovs_ros.nodes.runtime import config_dir
    from socovs_ros.tools.launch_parameters import node_parameters

    arg = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    config = config_dir()
    files = [arg['params_file'] or str(config / 'crs_a255.yaml')] + \
        ([arg['hand_eye_file']] if arg['hand_eye_file'] else [])
    sim_time = {'use_sim_time': _true(context, 'use_sim_time')}
    common = {**sim_time, 'target_file': arg['target_file']}
    ns = arg['namespace']
    urdf_path = arg['urdf_file'] or str(config / 'robots' / 'crs_a255.urdf')
    with open(urdf_path, encoding='utf-8') as stream:
        urdf = stream.read().replace(MOCK_PLUGIN, f'<plugin>{arg["hardware_plugin"]}</plugin>')
    camera = [('camera/image_raw', arg['image_topic']), ('camera/camera_info', arg['camera_info_topic'])]
    controller = {**node_parameters(files, 'visual_servo_controller', ns), **common,
                  'start_enabled': _true(context, 'start_enabled')}
    # the params file wires the chain: the controller's joint_controller (visual_servo_controller) is the
    # watchdog's joint_input, the watchdog's joint_controller the arm's forward_velocity_controller
    watchdog = {**node_parameters(files, 'command_watchdog', ns), **sim_time, 'space': 'joint'}
    tracker = {**node_parameters(files, 'feature_tracker', ns), **common,
               'debug_image': _true(context, 'debug_image')}
    launched = [
        Node(package='robot_state_publisher', executable='robot_state_publisher', namespace=ns,
             parameters=[{'robot_description': urdf, **sim_time}], output='screen')]
    servo = [
        Node(package='socovs_ros', executable='feature_tracker', name='feature_tracker', namespace=ns,
             parameters=[tracker], remappings=camera, output='screen'),
        Node(package='socovs_ros', executable='visual_servo_controller', name='visual_servo_controller',
             namespace=ns, parameters=[controller], output='screen', remappings=camera[1:]),
        Node(package='socovs_ros', executable='command_watchdog', name='command_watchdog', namespace=ns,
             parameters=[watchdog], output='screen'),
    ]
    if _true(context, 'servo'):
        launched += servo
    if _true(context, 'ros2_control'):
        launched += [
            Node(package='controller_manager', executable='ros2_control_node', namespace=ns, output='screen',
                 parameters=[str(config / 'ros2_control' / 'crs_a255_controllers.yaml'), sim_time]),
            Node(package='controller_manager', executable='spawner', namespace=ns, output='screen',
                 arguments=['joint_state_broadcaster', 'forward_velocity_controller',
                            '--controller-manager', 'controller_manager']),
        ]
    return launched


def generate_launch_description():
    return LaunchDescription([DeclareLaunchArgument(name, default_value=default, description=text)
                              for name, default, text in ARGUMENTS] + [OpaqueFunction(function=nodes)])
