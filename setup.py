"""Set-up of cage_planner, in the ament_python layout.

Installed by ``scripts/setup.sh`` with ``pip install --no-deps -e .`` into the
project's ``.venv``; ``colcon build`` on a ROS 2 machine uses it as well.
"""
from glob import glob

from setuptools import find_packages, setup

package_name = 'cage_planner'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    # The glob matches nothing while cage_planner/core/data/ does not exist.
    package_data={'cage_planner.core': ['data/*']},
    include_package_data=False,
    data_files=[
        ('share/ament_index/resource_index/packages',
            ['resource/' + package_name]),
        ('share/' + package_name,
            ['package.xml'] + sorted(glob('config/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='cage_planner maintainers',
    maintainer_email='maintainers@cage-planner.dev',
    description='Two-finger caging of 3D polyhedra (library, CLI, ROS 2 node).',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'cage-planner = cage_planner.app.cli:main',
            'cage_planner_node = cage_planner.ros.node:main',
        ],
    },
)
