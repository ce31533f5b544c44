from glob import glob

from setuptools import find_packages, setup

package_name = 'weed_graph'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='weedbot developers',
    maintainer_email='weedbot@example.com',
    description='The graph runner: starts, supervises and stops a node graph described in one YAML file.',
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'graph = weed_graph.cli:entry_point',
    ]},
)
