import pytest
import rclpy
from rclpy.parameter import Parameter as RclpyParameter

from weed_common.parameters import declare_parameters, Parameter, ParameterError

SPECS = [
    Parameter('rate', 10.0, 'Frames per second.', minimum=0.5, maximum=60.0),
    Parameter('mode', 'fast', 'Solver.', choices=['fast', 'exact']),
    Parameter('port', '/dev/ttyACM0', 'Serial port.',
              check=lambda v: None if v.startswith('/dev/') else 'not a device'),
]


def test_problem_rules():
    rate, mode, port = SPECS
    assert rate.problem(10.0) is None
    assert 'below its minimum' in rate.problem(0.1)
    assert 'above its maximum' in rate.problem(100.0)
    assert 'not one of' in mode.problem('slow')
    assert port.problem('COM3') == 'not a device'


def test_defaults_are_declared_with_descriptions(context):
    node = rclpy.create_node('params_defaults', context=context)
    try:
        values = declare_parameters(node, SPECS)
        assert values == {'rate': 10.0, 'mode': 'fast', 'port': '/dev/ttyACM0'}
        descriptor = node.describe_parameter('mode')
        assert 'Solver.' in descriptor.description and 'exact' in descriptor.description
        assert descriptor.floating_point_range == [] and node.describe_parameter('rate').floating_point_range
    finally:
        node.destroy_node()


def test_invalid_starting_value_is_refused_with_its_name(context):
    node = rclpy.create_node('params_bad', context=context,
                             parameter_overrides=[RclpyParameter('rate', value=500.0)])
    try:
        with pytest.raises(ParameterError, match=r'rate.*500'):
            declare_parameters(node, SPECS)
    finally:
        node.destroy_node()


def test_invalid_change_at_run_time_is_refused_and_value_kept(context):
    node = rclpy.create_node('params_change', context=context)
    try:
        declare_parameters(node, SPECS)
        result = node.set_parameters([RclpyParameter('mode', value='slow')])[0]
        assert not result.successful and 'not one of' in result.reason
        assert node.get_parameter('mode').value == 'fast'
        assert node.set_parameters([RclpyParameter('mode', value='exact')])[0].successful
    finally:
        node.destroy_node()
