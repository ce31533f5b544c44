from glob import glob

from setuptools import find_packages, setup

package_name = 'weed_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['shaders/*.vert', 'shaders/*.frag']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='weedbot developers',
    maintainer_email='weedbot@example.com',
    description='Stereo weed-scene simulator with exact ground truth; bags, datasets, a field-bed camera node and a '
                'truth detector node.',
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'sim = weed_sim.cli:entry_point',
        'sim_camera_node = weed_sim.camera_node:main',
        'truth_detector_node = weed_sim.truth_detector_node:main',
    ]},
)
