"""ament_python package: sonar_fusion_experiments."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'sonar_fusion_experiments'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.rviz') + glob('config/*.json')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='sonar-fusion maintainers',
    maintainer_email='maintainers@sonar-fusion.org',
    description="The paper's experiment harness, the launch file and the views of the sonar-fusion suite.",
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'table1 = sonar_fusion_experiments.table1:main',
            'bag_convergence = sonar_fusion_experiments.bag_convergence:main',
            'make_pairs = sonar_fusion_experiments.pairs:main',
            'fuse_world = sonar_fusion_experiments.fuse_world:main',
            'sonar_fusion_demo = sonar_fusion_experiments.demo:main',
        ],
    },
)
