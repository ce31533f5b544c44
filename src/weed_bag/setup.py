from setuptools import find_packages, setup

package_name = 'weed_bag'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='weedbot developers',
    maintainer_email='weedbot@example.com',
    description=('rosbag2 bags with MCAP storage: reader, writer, player, recorder and the bag record|play|info '
                 'command.'),
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'bag = weed_bag.cli:entry_point',
    ]},
)
