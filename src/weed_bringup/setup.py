from glob import glob

from setuptools import find_packages, setup

package_name = 'weed_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='weedbot developers',
    maintainer_email='weedbot@example.com',
    description='weedbot bring-up: graph files, the main command, frame gate, topic monitor, weeds report, relay, '
                'live view and Foxglove bridge.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'relay = weed_bringup.relay:main',
            'frame_gate = weed_bringup.frame_gate:main',
            'topic_monitor = weed_bringup.topic_monitor:main',
            'weeds_report = weed_bringup.weeds_report:main',
            'live_view = weed_bringup.live_view:main',
            'foxglove_bridge = weed_bringup.foxglove_bridge:main',
            'foxglove-probe = weed_bringup.foxglove_probe:entry_point',
            'main = weed_bringup.main:entry_point',
        ],
    },
)
