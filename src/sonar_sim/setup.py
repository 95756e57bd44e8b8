"""ament_python package: sonar_sim."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'sonar_sim'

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
    description='Worlds, a sonar-ring robot and noisy ray tracing for the sonar-fusion suite.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'make_worlds = sonar_sim.world_designs:main',
            'sonar_sim_node = sonar_sim.nodes.sim_node:main',
            'record_bag = sonar_sim.bag_record:main',
            'bag_recorder = sonar_sim.nodes.recorder_node:main',
            'bag_player = sonar_sim.nodes.player_node:main',
        ],
    },
)
