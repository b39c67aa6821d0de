"""The mock loop under `ros2 launch` (a ROS 2 install with launch_ros; the PyPI wheels have none).

    ros2 launch socovs_ros socovs_mock.launch.py case:=case3_rot180 method:=soco start_enabled:=true

Starts the same four nodes (controller -> command_watchdog -> mock) with the same parameters as
`socovs-demo` (config/mock_demo.yaml plus the case's overrides from socovs_ros.tools.loop_parameters),
without the recorder. With start_enabled:=false, enable with `ros2 service call
/visual_servo_controller/enable std_srvs/srv/SetBool "{data: true}"`. With keystore:=<dir>
(socovs-keystore create <dir>), security is enforced and each node runs as enclave /socovs/<node> of it
(docs/security.md); the ros2 CLI then needs the operator's enclave.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from socovs_ros.tools.launch_parameters import parameter_description


def nodes(context):
    import tempfile

    import yaml

    from socovs_ros.core.scenario import load_scenario
    from socovs_ros.nodes.runtime import config_dir, resolve_case
    from socovs_ros.tools.loop_parameters import loop_parameters

    path = resolve_case(LaunchConfiguration('case').perform(context))
    enabled = LaunchConfiguration('start_enabled').perform(context).lower() in ('true', '1')
    overrides = loop_parameters(path, load_scenario(path), LaunchConfiguration('method').perform(context),
                                {'start_enabled': enabled})
    # node-specific sections in a second file: they win over config/mock_demo.yaml's (a dict given to
    # launch_ros may be written under /**, which loses against a node's own section)
    with tempfile.NamedTemporaryFile('w', prefix='socovs_mock_', suffix='.yaml', delete=False) as case_file:
        yaml.safe_dump({name: {'ros__parameters': values} for name, values in overrides.items()}, case_file)
    params = [str(config_dir() / 'mock_demo.yaml'), case_file.name]
    secure, enclave = security(LaunchConfiguration('keystore').perform(context))
    return secure + [
        Node(package='socovs_ros', executable='mock_camera_robot', name='mock_camera_robot', output='screen',
             parameters=params, ros_arguments=enclave('mock_camera_robot')),
        Node(package='socovs_ros', executable='feature_tracker', name='feature_tracker', output='screen',
             parameters=params, ros_arguments=enclave('feature_tracker')),
        Node(package='socovs_ros', executable='command_watchdog', name='command_watchdog', output='screen',
             parameters=params, ros_arguments=enclave('command_watchdog')),
        Node(package='socovs_ros', executable='visual_servo_controller', name='visual_servo_controller',
             output='screen', parameters=params, ros_arguments=enclave('visual_servo_controller')),
    ]


def security(keystore: str):
    """With a keystore: the ROS_SECURITY_* environment (enforced), and each node's --enclave argument."""
    from socovs_ros.tools.ros_processes import secure_environment
    from socovs_ros.tools.security_policy import enclave_path
    if not keystore:
        return [], lambda node: []
    actions = [SetEnvironmentVariable(name, value) for name, value in secure_environment(keystore).items()]
    return actions, lambda node: ['--enclave', enclave_path(node)]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('case', default_value='case1_general',
                              description='case name in config/cases, or a scenario file'),
        DeclareLaunchArgument('method', default_value='soco',
                              description=parameter_description('visual_servo_controller', 'method')),
        DeclareLaunchArgument('start_enabled', default_value='true',
                              description=parameter_description('visual_servo_controller', 'start_enabled')),
        DeclareLaunchArgument('keystore', default_value='',
                              description="SROS2 keystore (socovs-keystore create): security enforced, "
                              "each node its /socovs/<node> enclave; '': security off"),
        OpaqueFunction(function=nodes),
    ])
