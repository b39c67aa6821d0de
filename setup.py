"""ament_python package socovs_ros: installs with colcon build or pip install -e ."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'socovs_ros'

setup(
    name=package_name,
    version='0.1.0',
    # only the library: not test/ nor bench/ (both run from the source tree)
    packages=find_packages(include=[package_name, package_name + '.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/cases', glob('config/cases/*.yaml')),
        ('share/' + package_name + '/config/targets', glob('config/targets/*.yaml')),
        ('share/' + package_name + '/config/camera_info', glob('config/camera_info/*.yaml')),
        ('share/' + package_name + '/config/sweeps', glob('config/sweeps/*.yaml')),
        ('share/' + package_name + '/config/robots', glob('config/robots/*.urdf')),
        ('share/' + package_name + '/config/ros2_control', glob('config/ros2_control/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'clarabel', 'opencv-python-headless', 'rosbags',
                      'pyyaml', 'matplotlib', 'cryptography'],
    extras_require={'dask': ['dask[distributed]']},   # socovs-sweep --dask
    zip_safe=True,
    maintainer='socovs_ros maintainers',
    maintainer_email='socovs@example.com',
    description='SOCO visual servoing for an eye-in-hand arm, with IBVS/PBVS baselines.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'feature_tracker = socovs_ros.nodes.feature_tracker:main',
            'visual_servo_controller = socovs_ros.nodes.visual_servo_controller:main',
            'mock_camera_robot = socovs_ros.nodes.mock_camera_robot:main',
            'command_watchdog = socovs_ros.nodes.command_watchdog:main',
            'socovs-sim = socovs_ros.tools.sim_cli:main',
            'socovs-compare = socovs_ros.tools.compare_cli:main',
            'socovs-track = socovs_ros.tools.track_cli:main',
            'socovs-demo = socovs_ros.tools.demo:main',
            'socovs-sweep = socovs_ros.tools.sweep_cli:main',
            'socovs-keystore = socovs_ros.tools.keystore_cli:main',
            'socovs-calibrate = socovs_ros.tools.calibrate_cli:main',
            'socovs-target = socovs_ros.tools.target_cli:main',
        ],
    },
)
