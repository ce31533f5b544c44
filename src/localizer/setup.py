from glob import glob

from setuptools import find_packages, setup

package_name = 'localizer'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='weedbot developers',
    maintainer_email='weedbot@example.com',
    description='Representative depth, 3D aim point, hand-eye transform and tracking of detected weeds.',
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'localizer_node = localizer.node:main',
        'tf_publisher = localizer.tf_publisher:main',
    ]},
)
