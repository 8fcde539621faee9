from glob import glob

from setuptools import find_packages, setup

package_name = 'hedra_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='HEDRA developers',
    maintainer_email='hedra-dev@example.com',
    description='HEDRA bringup: launch files, bringup configs, one-process runner, demo.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'hedra-bringup = hedra_bringup.bringup:main',
            'hedra-demo = hedra_bringup.demo:main',
            'hedra = hedra_bringup.hedra_cli:main',
        ],
    },
)
