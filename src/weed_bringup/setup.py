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
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='weedbot developers',
    maintainer_email='weedbot@example.com',
    description='weedbot bring-up: graph runner, bag record/play, the main replay job.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'bag = weed_bringup.bag.cli:entry_point',
            'graph = weed_bringup.graph.cli:entry_point',
            'relay = weed_bringup.relay:main',
            'frame_gate = weed_bringup.frame_gate:main',
            'topic_monitor = weed_bringup.topic_monitor:main',
            'weeds_report = weed_bringup.weeds_report:main',
            'main = weed_bringup.main:entry_point',
            'pipeline-bench = weed_bringup.pipeline_bench:entry_point',
            'eval-report = weed_bringup.evaluation_report:entry_point',
            'faults = weed_bringup.fault_cli:faults_entry_point',
            'soak = weed_bringup.fault_cli:soak_entry_point',
            'bad-input = weed_bringup.bad_input_cli:entry_point',
        ],
    },
)
