from glob import glob

from setuptools import find_packages, setup

package_name = 'laser_driver'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/doc', glob('doc/*.md')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='weedbot developers',
    maintainer_email='weedbot@example.com',
    description='Serial protocol and client of the laser unit, pointing geometry, device simulator, laser node.',
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'laser_driver_node = laser_driver.node:main',
        'laser-device-sim = laser_driver.simulator:main',
    ]},
)
