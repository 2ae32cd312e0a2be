from glob import glob

from setuptools import find_packages, setup

package_name = 'corneal_cut_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
        ('share/' + package_name + '/msg_docs', glob('msg_docs/*.md')),
    ],
    python_requires='>=3.10',
    install_requires=[
        'numpy>=1.24',
        'numba>=0.59',
        'rosbags>=0.11',
        'mcap>=1.6',
        'rerun-sdk>=0.41',
        'PyYAML>=6.0',
        'matplotlib>=3.8',
        'scipy>=1.11',
        'lmfit>=1.3',
        'tqdm>=4.66',
    ],
    extras_require={
        'ros': [
            'ros-jazzy-rclpy[fastrtps]>=7.1',
            'ros-jazzy-common-interfaces>=5.3',
        ],
        # sweeps on an existing dask.distributed cluster (--scheduler)
        'cluster': [
            'distributed>=2024.1',
        ],
        'test': [
            'pytest>=8',
            'pytest-timeout>=2.3',
            'pytest-xdist>=3.8',
            'distributed>=2024.1',
        ],
    },
    zip_safe=False,
    maintainer='corneal_cut_sim maintainers',
    maintainer_email='maintainers@example.org',
    description=(
        'Real-time explicit FE simulation of keratome cutting of a pressurised '
        'ovine cornea, with an rclpy node'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'corneal-cut-sim = corneal_cut_sim.cli:main',
            'cutting_node = corneal_cut_sim.node:main',
            'cutting_lifecycle_node = corneal_cut_sim.node:lifecycle_main',
        ],
    },
)
