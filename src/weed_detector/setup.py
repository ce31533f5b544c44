from glob import glob

from setuptools import find_packages, setup

package_name = 'weed_detector'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/weights', glob('weights/*.pt') + glob('weights/*.md')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='weedbot developers',
    maintainer_email='weedbot@example.com',
    description='MCS-YOLOv8 and YOLOv8n in plain torch.',
    license='Apache-2.0',
    entry_points={'console_scripts': ['weed-detector = weed_detector.cli:entry_point',
                                      'detector_node = weed_detector.node:main']},
)
