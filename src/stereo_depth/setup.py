from glob import glob

from setuptools import find_packages, setup

package_name = 'stereo_depth'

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
    description='OAK-D-SR camera, stereo calibration, RAFT-Stereo and SGBM, the disparity node.',
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'camera_node = stereo_depth.camera_node:main',
        'rectify_node = stereo_depth.rectify_node:main',
        'disparity_node = stereo_depth.disparity_node:main',
        'stereo-calibrate = stereo_depth.calibration_cli:entry_point',
        'stereo-eval = stereo_depth.evaluation_cli:entry_point',
        'raft-stereo = stereo_depth.raft.cli:entry_point',
        'stereo-bench = stereo_depth.benchmark:entry_point',
        'raft-stereo-train = stereo_depth.raft.train:entry_point',
    ]},
)
