from setuptools import find_packages, setup

package_name = 'hedra_sim'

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
    maintainer='HEDRA developers',
    maintainer_email='hedra-dev@example.com',
    description='HEDRA physics simulation: MuJoCo model from the profile, simulated board.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'hedra-sim = hedra_sim.cli:main',
            'hedra-sim-board = hedra_sim.sim_board:main',
        ],
    },
)
