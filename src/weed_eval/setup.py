from setuptools import find_packages, setup

package_name = 'weed_eval'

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
    description=('Measuring and reliability tools of the weedbot graph: paper tables, pointing trials, benchmarks, '
                 'bad input, faults, soak, the evaluation report.'),
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'pipeline-bench = weed_eval.pipeline_bench:entry_point',
        'eval-report = weed_eval.evaluation_report:entry_point',
        'faults = weed_eval.fault_cli:faults_entry_point',
        'soak = weed_eval.fault_cli:soak_entry_point',
        'bad-input = weed_eval.bad_input_cli:entry_point',
        'localizer-accuracy = weed_eval.accuracy:entry_point',
        'laser-verify = weed_eval.pointing:entry_point',
        'laser-calibrate = weed_eval.laser_calibration:entry_point',
        'wls-bench = weed_eval.wls_bench:entry_point',
        'hop-bench = weed_eval.hop_bench:entry_point',
        'aim-eval = weed_eval.aim_eval:entry_point',
        'field-trial = weed_eval.field_trial:entry_point',
    ]},
)
