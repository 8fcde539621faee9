from setuptools import find_packages, setup

package_name = 'hedra_gripper'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'README.md']),
        ('share/' + package_name + '/config', ['config/gripper.yaml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='HEDRA developers',
    maintainer_email='hedra-dev@example.com',
    description='HEDRA three-jaw gripper: linkage kinematics, grasp behaviour, Grasp action node.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'gripper_node = hedra_gripper.gripper_node:main',
            'gripper_mock_board = hedra_gripper.mock_board_main:main',
        ],
    },
)
