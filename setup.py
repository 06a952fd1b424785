"""ament_python set-up of fjr_control.

``colcon build`` runs this file through setuptools' install/develop commands,
which honour setup.cfg and put the console scripts into lib/fjr_control,
where ``ros2 run`` looks. A pip install builds a wheel instead, which ignores
setup.cfg and puts console scripts into bin/; for that case the wheel also
carries small launchers in lib/fjr_control that exec the bin/ scripts, so a
virtual environment on AMENT_PREFIX_PATH works with ``ros2 run`` too.
"""

import sys
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "fjr_control"
EXECUTABLES = {
    "fjr_controller": "fjr_control.ros.controller_node:main",
    "fjr_plant_sim": "fjr_plant_sim.node:main",
    "fjr_recorder": "fjr_control.ros.recorder_node:main",
    "fjr": "fjr_control.cli:main",
}

data_files = [
    ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
    (f"share/{PACKAGE}", ["package.xml"]),
    (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
    # Parameter files for the controller only, put on top of a scenario (a second --params-file).
    (f"share/{PACKAGE}/config/overlays", sorted(glob("config/overlays/*.yaml"))),
]
if any(command in sys.argv for command in ("bdist_wheel", "editable_wheel")):
    data_files.append((f"lib/{PACKAGE}", [f"resource/launchers/{name}" for name in EXECUTABLES]))

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    data_files=data_files,
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="fjr_control maintainers",
    maintainer_email="maintainers@fjr-control.invalid",
    description="FAT adaptive sliding control of a single-link flexible-joint robot",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={"console_scripts": [f"{name} = {target}" for name, target in EXECUTABLES.items()]},
)
