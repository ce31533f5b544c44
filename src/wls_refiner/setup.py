from glob import glob

from setuptools import find_packages, setup

package_name = 'wls_refiner'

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
    description='Detection-guided adaptive WLS refinement of disparity maps.',
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'wls_refiner_node = wls_refiner.node:main',
    ]},
)
