from glob import glob

from setuptools import Extension, find_packages, setup

package_name = 'relloc_filters'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    # The compiled RINCF step (relloc_filters.core.attitude.rincf_fast uses it when built,
    # else its Python step; optional: a machine without a C compiler still installs).
    # -ffp-contract=off: no fused multiply-add, the same rounding as the Python step.
    ext_modules=[
        Extension(
            'relloc_filters.core.attitude._rincf_kernel',
            ['relloc_filters/core/attitude/_rincf_kernel.c'],
            extra_compile_args=['-O2', '-ffp-contract=off', '-fno-fast-math'],
            optional=True,
        )
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='relloc developers',
    maintainer_email='relloc-dev@example.com',
    description='Relative pose and attitude estimation for relloc: 2.5D and SE(3) invariant EKFs, EKF and steady-state baselines, the RINCF attitude filter and its NCF/EKF baselines (thesis ch. 3-4).',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'attitude_node = relloc_filters.attitude_node:main',
            'relative_pose_node = relloc_filters.relative_pose_node:main',
            'tune = relloc_filters.tune_cli:main',
        ],
    },
)
