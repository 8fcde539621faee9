from setuptools import find_packages, setup

package_name = 'hedra_driver'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'README.md', 'PROTOCOL.md']),
        ('share/' + package_name + '/config', ['config/calibration.yaml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='HEDRA developers',
    maintainer_email='hedra-dev@example.com',
    description='HEDRA driver: wire protocol, length-counts mapping, driver node, mock board.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'driver_node = hedra_driver.driver_node:main',
            'hedra-mock-board = hedra_driver.mock_board:main',
        ],
    },
)
