"""ament_python package: astar_planner."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'astar_planner'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='sonar-fusion maintainers',
    maintainer_email='maintainers@sonar-fusion.org',
    description='A* planning on fused occupancy grids with the paper metrics.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'astar_planner_node = astar_planner.nodes.planner_node:main',
        ],
    },
)
