"""ament_python package: fusion_mapper."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'fusion_mapper'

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
    description='Inverse sonar model and four fusion rules building occupancy grids.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'fusion_mapper_node = fusion_mapper.nodes.mapper_node:main',
            'bag_to_map = fusion_mapper.bag_to_map:cli',
            'merge_evidence = fusion_mapper.merge_evidence:cli',
            'evidence_merger = fusion_mapper.nodes.merger_node:main',
        ],
    },
)
