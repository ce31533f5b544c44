"""Static TF publisher: the camera's mount and the hand-eye calibration on `/tf_static`.

Publishes once, in one tf2_msgs/TFMessage on `/tf_static` (reliable, transient local, keep-last 1, as
tf2_ros' StaticTransformBroadcaster: a subscriber that comes later still gets it), the transforms
- `base_frame` -> camera optical frame: the camera's pose on the robot (`camera_mount.xyz`, `.rpy`);
- camera optical frame -> laser frame: the inverse of the hand-eye YAML's laser_from_camera matrix.
The two frame names are the hand-eye YAML's (`child_frame`, `parent_frame`), the same file the
localizer node reads, so the tree and the targets' frames cannot disagree. `localizer.frames` has the
maths and the conventions.
"""
from __future__ import annotations

import math

from geometry_msgs.msg import TransformStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from tf2_msgs.msg import TFMessage

from localizer.frames import camera_tree, matrix_from_xyz_rpy, StaticTransform
from localizer.hand_eye import HandEye, HandEyeError
from localizer.node import default_hand_eye_file
from weed_common.diagnostics import NodeDiagnostics
from weed_common.node_main import main_for, StartupError
from weed_common.parameters import declare_parameters, Parameter

STATIC_TF_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _three_finite(name: str):
    def check(value) -> str | None:
        try:
            numbers = [float(v) for v in value if isinstance(v, (int, float)) and not isinstance(v, bool)]
            count = len(value)
        except TypeError:
            numbers, count = [], 0
        if count != 3 or len(numbers) != 3 or not all(map(math.isfinite, numbers)):
            shown = value if isinstance(value, (str, bool, int, float)) else list(value)
            return f'{name} must be three finite numbers, got {shown}'
        return None
    return check


PARAMETERS = [
    Parameter('hand_eye_file', '', 'YAML with the 4x4 camera-optical-to-laser transform and the two frame names; '
              "empty = the package's config/hand_eye.yaml (the localizer node's parameter of the same name).",
              read_only=True),
    Parameter('base_frame', 'base_link', "The robot's frame the camera is mounted on (REP-105).", read_only=True,
              check=lambda v: None if v else 'base_frame must not be empty'),
    # Dynamically typed: rclpy would refuse an integer list ([0, 0, 1]) for a float one; _three_finite checks them.
    Parameter('camera_mount.xyz', [0.0, 0.0, 0.3], "The camera optical frame's origin in base_frame (m).",
              read_only=True, dynamic_typing=True, check=_three_finite('camera_mount.xyz')),
    Parameter('camera_mount.rpy', [math.pi, 0.0, -math.pi / 2], "The camera optical frame's orientation in "
              'base_frame: roll, pitch, yaw about the fixed x, y, z axes (rad); the default looks straight down '
              "with the image's top towards the robot's front.", read_only=True, dynamic_typing=True,
              check=_three_finite('camera_mount.rpy')),
]


def transform_message(transform: StaticTransform, stamp) -> TransformStamped:
    message = TransformStamped(child_frame_id=transform.child_frame)
    message.header.frame_id = transform.parent_frame
    message.header.stamp = stamp
    t, q = transform.translation, transform.quaternion
    message.transform.translation.x, message.transform.translation.y, message.transform.translation.z = map(float, t)
    rotation = message.transform.rotation
    rotation.x, rotation.y, rotation.z, rotation.w = map(float, q)
    return message


class TfPublisherNode(Node):
    def __init__(self) -> None:
        super().__init__('tf_publisher')
        p = declare_parameters(self, PARAMETERS)
        path = p['hand_eye_file'] or default_hand_eye_file()
        try:
            hand_eye = HandEye.load(path)
        except HandEyeError as exc:
            raise StartupError(str(exc)) from None
        mount = matrix_from_xyz_rpy(p['camera_mount.xyz'], p['camera_mount.rpy'])
        self.transforms = camera_tree(p['base_frame'], mount, hand_eye)
        self.diagnostics = NodeDiagnostics(self)
        self.publisher = self.create_publisher(TFMessage, '/tf_static', STATIC_TF_QOS)
        stamp = self.get_clock().now().to_msg()
        self.publisher.publish(TFMessage(transforms=[transform_message(t, stamp) for t in self.transforms]))
        tree = ' -> '.join([self.transforms[0].parent_frame] + [t.child_frame for t in self.transforms])
        self.diagnostics.set_value('tree', tree)
        self.get_logger().info(f'published /tf_static: {tree} (hand-eye from {path})')


main = main_for(TfPublisherNode)
