"""ament_python package: sonar_fusion_common."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'sonar_fusion_common'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={PACKAGE: ['worlds/*.yaml', 'worlds/*.pgm', 'rings/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/worlds', sorted(glob(PACKAGE + '/worlds/*.yaml') + glob(PACKAGE + '/worlds/*.pgm'))),
        ('share/' + PACKAGE + '/rings', sorted(glob(PACKAGE + '/rings/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='sonar-fusion maintainers',
    maintainer_email='maintainers@sonar-fusion.org',
    description='What the sonar-fusion packages share: grid geometry, map I/O, worlds, rings, QoS, parameters.',
    license='Apache-2.0',
)
