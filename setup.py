"""Build script for the contwrench_ros ament_python package."""

import os
from glob import glob
from typing import Iterator, List, Tuple

from setuptools import find_packages, setup

PACKAGE_NAME = 'contwrench_ros'
SHARE = os.path.join('share', PACKAGE_NAME)


def bag_data_files(root: str = 'bags') -> Iterator[Tuple[str, List[str]]]:
    """Yield one data_files entry per directory under ``root``.

    A rosbag2 bag is a directory (metadata.yaml plus .mcap/.db3 files); each
    directory below ``bags/`` is installed to ``share/contwrench_ros/<same
    relative path>`` so bag directories keep their layout. Hidden files and
    directories are skipped, and so are scripts (``make_samples.sh``
    regenerates the bags in a source tree; it is not installed). Yields nothing when ``root`` is missing or empty.
    """
    if not os.path.isdir(root):
        return
    for directory, subdirs, files in sorted(os.walk(root)):
        subdirs[:] = sorted(d for d in subdirs if not d.startswith('.'))
        paths = sorted(os.path.join(directory, name) for name in files
                       if not name.startswith('.') and not name.endswith('.sh'))
        if paths:
            yield os.path.join(SHARE, directory), paths


setup(
    name=PACKAGE_NAME,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages',
            ['resource/' + PACKAGE_NAME]),
        (SHARE, ['package.xml']),
        (os.path.join(SHARE, 'config'), sorted(glob('config/*.yaml') + glob('config/*.rviz'))),
        (os.path.join(SHARE, 'launch'), sorted(glob('launch/*.launch.py'))),
        # A launcher on <prefix>/bin, which install/setup.bash puts on PATH;
        # the console scripts themselves live in lib/contwrench_ros.
        ('bin', ['scripts/contwrench']),
        *bag_data_files(),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='contwrench maintainers',
    maintainer_email='maintainer@contwrench.dev',
    description='Intrinsic wrench estimation for multi-segment continuum '
                'robots (Xu & Simaan, IEEE T-RO 2010) with ROS 2 nodes.',
    license='Apache-2.0',
    # setuptools >= 72 ignores tests_require (and warns); the test tools are
    # declared as an extra instead, as newer ROS 2 package templates do.
    # 'archive': `contwrench process DIR` on a Dask cluster (--scheduler) and its progress bar
    extras_require={'test': ['pytest', 'hypothesis'],
                    'archive': ['dask[distributed]>=2026.11.0', 'tqdm>=4.70']},
    entry_points={
        'console_scripts': [
            'wrench_estimator = contwrench_ros.nodes.wrench_estimator:main',
            'load_cell_sim = contwrench_ros.nodes.load_cell_sim:main',
            'haptic_bridge = contwrench_ros.nodes.haptic_bridge:main',
            'contwrench = contwrench_ros.cli:main',
        ],
    },
)
