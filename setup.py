# Copyright 2026 hasel_ssm_ros contributors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""Setup script of the ament_python package hasel_ssm_ros."""

from glob import glob
import os

from setuptools import find_packages
from setuptools import setup

package_name = 'hasel_ssm_ros'

# The single list of console scripts.  test/test_colcon_build.py reads this
# assignment (with ast.literal_eval) and checks that every script is installed
# into lib/hasel_ssm_ros/ by colcon, so keep it a plain literal list of
# 'name = module:function' strings.
CONSOLE_SCRIPTS = [
    'bench_modeling = hasel_ssm_ros.bench.modeling:main',
    'bench_rig = hasel_ssm_ros.bench.rig:main',
    'bench_inverse = hasel_ssm_ros.bench.inverse:main',
    'bench_control = hasel_ssm_ros.bench.control:main',
    'bench_feedforward = hasel_ssm_ros.bench.feedforward:main',
    'workflow = hasel_ssm_ros.bench.workflow:main',
    'bench_ros_graph = hasel_ssm_ros.bench.ros_graph:main',
    'bench_recorder = hasel_ssm_ros.bench.recorder:main',
    'bench_model_update = hasel_ssm_ros.bench.model_update:main',
    'bench_rclpy_floor = hasel_ssm_ros.bench.rclpy_floor:main',
    'bench_device_mac = hasel_ssm_ros.bench.device_mac:main',
    'bench_recording = hasel_ssm_ros.bench.recording:main',
    'joint_sim = hasel_ssm_ros.nodes.programs:joint_sim',
    'reference = hasel_ssm_ros.nodes.programs:reference',
    'excitation = hasel_ssm_ros.nodes.programs:excitation',
    'feedforward = hasel_ssm_ros.nodes.programs:feedforward',
    'pi_feedback = hasel_ssm_ros.nodes.programs:pi_feedback',
    'clutch_scheduler = hasel_ssm_ros.nodes.programs:clutch_scheduler',
    'safety_supervisor = hasel_ssm_ros.nodes.programs:safety_supervisor',
    'hardware_bridge = hasel_ssm_ros.nodes.programs:hardware_bridge',
    'recorder = hasel_ssm_ros.nodes.programs:recorder',
    'trainer = hasel_ssm_ros.nodes.trainer:main',
    'bringup = hasel_ssm_ros.bringup:main',
    'import_data = hasel_ssm_ros.io.import_data:main',
    'model_report = hasel_ssm_ros.bench.model_report:main',
]


def _files(pattern):
    """Return the sorted files matching ``pattern`` (may be empty)."""
    return sorted(path for path in glob(pattern) if os.path.isfile(path))


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages',
            ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', _files('config/*.yaml')),
        ('share/' + package_name + '/config/sros2', _files('config/sros2/*.xml')),
        ('share/' + package_name + '/msg_defs/msg', _files('msg_defs/msg/*.msg')),
        ('share/' + package_name + '/launch', _files('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    author='hasel_ssm_ros contributors',
    maintainer='hasel_ssm_ros maintainers',
    maintainer_email='maintainers@users.noreply.haselssmros.example',
    keywords=['ROS', 'HASEL', 'spectral submanifold', 'reduced-order model'],
    classifiers=[
        'Intended Audience :: Developers',
        'License :: OSI Approved :: Apache Software License',
        'Programming Language :: Python',
        'Topic :: Software Development',
    ],
    description='Slow-manifold and adiabatic SSM modelling of HASEL actuators for ROS 2.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': CONSOLE_SCRIPTS,
    },
)
