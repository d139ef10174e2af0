import glob
import os

from setuptools import find_packages, setup

package_name = 'tether_formation'


def config_files():
    """Return the data_files entries installing config/ to share/<package>/config.

    config here is a link to the repository's top-level config/ folder.
    """
    entries = []
    for directory in sorted({os.path.dirname(p) for p in glob.glob('config/**/*.*',
                                                                   recursive=True)}):
        files = sorted(p for p in glob.glob(os.path.join(directory, '*.*'))
                       if os.path.isfile(p))
        entries.append((os.path.join('share', package_name, directory), files))
    return entries


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        *config_files(),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='tether_formation maintainers',
    maintainer_email='maintainers@tether-formation.org',
    description='Simulator, planner and tension controller for a spinning tethered formation',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'simulator = tether_formation.ros.simulator_node:main',
            'tension_controller = tether_formation.ros.tension_controller_node:main',
            'recorder = tether_formation.ros.recorder_node:main',
            'planner = tether_formation.ros.planner_node:main',
            'fault_relay = tether_formation.ros.fault_relay_node:main',
        ],
    },
)
