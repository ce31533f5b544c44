"""Laser driver: a lifecycle node that points the laser unit at weed targets over a serial line.

States (lifecycle_msgs): unconfigured -> configure (port opened, handshake, device alive) ->
inactive -> activate (armed, only while the device reports the interlock closed) -> active.
The device itself enforces the safety (heartbeat watchdog, maximum on-time, interlock, e-stop,
no firing while moving or disarmed); this node only requests, and disarms on deactivate, on
shutdown, on any device fault, on `estop` (std_msgs/Bool true), on a lost link and when the
target data goes stale. Once disarmed for any reason other than a transition, it re-arms only
through `~/arm` (std_srvs/SetBool) or deactivate + activate.

The shot rules (which target, prediction, settle, the crops' no-fire zone, stale data, faults,
arming, reconnection) are the ROS-free `controller.ShotController`'s; this node wires it to the
parameters, `weeds/targets` (its targets and crops), `estop`, `~/arm`, the lifecycle and the serial
device, and runs it once per heartbeat. It publishes `laser/state` (weed_msgs/LaserState) every
heartbeat and /diagnostics. On a lost serial link it reports FAULT_LINK_LOST with the laser off and
reconnects with back-off.

Laser-camera calibration (weed_eval `laser-calibrate --live`): `~/calibrating` (std_srvs/SetBool) enters
or leaves the controller's calibrating mode, where no target is shot; `~/calibration_beam`
(weed_msgs/srv/CalibrationBeam) then aims, pulses the beam for at most `calibration_pulse_max_s`, or
switches it off, under the controller's rules (a shot's interlocks) and the device's own. Services, not
an action: each request is one short exchange with the device (the settle is the client's to wait, so
the heartbeat never waits behind it), and the client's grid of angles is its own loop.
"""
from __future__ import annotations

import dataclasses
import time

from lifecycle_msgs.msg import State as StateMsg
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.time import Time
from std_msgs.msg import Bool
from std_srvs.srv import SetBool

from laser_driver.controller import (Aim, CalibrationRefused, ControllerSettings, Decision, DEFAULTS, Fire, MakeSafe,
                                     Reconnect, ShotController, StopBeam, Target, TargetFrame)
from laser_driver.device import (DeviceError, DeviceProtocolError, DeviceRefused, DeviceStatus, DeviceTimeout,
                                 LaserDevice, LinkLost)
from laser_driver.geometry import GalvoGeometry, PanTiltGeometry
from laser_driver.targeting import POLICIES
from weed_common.diagnostics import NodeDiagnostics
from weed_common.node_main import main_for, StartupError
from weed_common.parameters import declare_parameters, Parameter
from weed_common.qos import publisher_qos
from weed_common.sync import stamp_ns
from weed_msgs.msg import LaserState, WeedTarget, WeedTargetArray
from weed_msgs.srv import CalibrationBeam

LINK_ERRORS = (LinkLost, DeviceTimeout)
PARAMETERS = [
    Parameter('port', '/dev/ttyACM0', 'Serial device of the laser unit (a symlink such as '
              '/dev/serial/by-id/... survives re-plugging).', read_only=True),
    Parameter('baudrate', 115200, 'Serial speed (bit/s).', minimum=1200, maximum=4_000_000, read_only=True),
    Parameter('request_timeout_s', 0.2, 'Wait for each reply before a retry (s).', minimum=0.01, maximum=5.0,
              read_only=True),
    Parameter('heartbeat_period_s', DEFAULTS.step_period_s, 'Heartbeat and status poll period (s); must be well '
              "under the device's heartbeat timeout.", minimum=0.01, maximum=5.0, read_only=True),
    Parameter('start_state', 'unconfigured', 'Lifecycle state to reach at start without a manager.',
              choices=['unconfigured', 'inactive', 'active'], read_only=True),
    Parameter('geometry', 'pan_tilt', 'Pointing unit: pan_tilt (two servos) or galvo (two mirrors).',
              choices=['pan_tilt', 'galvo'], read_only=True),
    Parameter('pan_offset', 0.0, 'Pan angle of the mechanical zero in the laser frame (rad).', minimum=-3.2,
              maximum=3.2, read_only=True),
    Parameter('tilt_offset', 0.0, 'Tilt angle of the mechanical zero in the laser frame (rad).', minimum=-3.2,
              maximum=3.2, read_only=True),
    Parameter('tilt_axis_offset_m', 0.0, 'pan_tilt: distance from the pan axis to the tilt axis along the beam '
              '(m).', minimum=0.0, maximum=1.0, read_only=True),
    Parameter('mirror_separation_m', 0.01, 'galvo: distance between the two mirrors (m).', minimum=0.0,
              maximum=1.0, read_only=True),
    Parameter('policy', DEFAULTS.policy, 'Which target next: highest_score, nearest (least slew) or '
              'shortest_path (least total slew over all current targets).', choices=list(POLICIES)),
    Parameter('dwell_s', DEFAULTS.dwell_s, 'Laser on-time per target (s); the device caps it at its own maximum.',
              minimum=0.001, maximum=10.0),
    Parameter('predict', DEFAULTS.predict, 'Aim a moving target where it will be when the shot starts.'),
    Parameter('sweep', DEFAULTS.sweep, "With predict: the beam follows a moving target through the shot (the unit's "
              'SWEEP command: constant axis rates, from where the plant is as the shot starts to where it is as it '
              'ends); off, or on a unit without SWEEP, the beam holds still at the middle of the shot.'),
    Parameter('settle_timeout_s', DEFAULTS.settle_timeout_s, 'Give up a target whose axes have not settled in this '
              'time (s).', minimum=0.01, maximum=10.0),
    Parameter('stale_after_s', DEFAULTS.stale_after_s, 'Target data older than this disarms the laser (s).',
              minimum=0.01, maximum=60.0),
    Parameter('crop_margin_m', DEFAULTS.crop_margin_m, "Never fire while the beam's ground point is closer than this "
              "to a crop's footprint (its radius around its position), the crops moving with the bed over the shot "
              '(m); 0 still spares the footprint itself.', minimum=0.0, maximum=0.5),
    Parameter('min_shot_spacing_m', DEFAULTS.min_shot_spacing_m, 'A target this close (m) to where an earlier shot '
              'was aimed (moved on with its velocity) counts as shot: a plant whose track breaks up is not shot '
              'again and again.', minimum=0.0, maximum=0.5),
    Parameter('crop_memory_s', DEFAULTS.crop_memory_s, 'Every sighting of a crop within this time (s) keeps the beam '
              'away, each predicted from its own frame: a crop the detector misses in one frame is still there, and '
              'one whose estimated place or extent wanders is kept clear of wherever it was seen.', minimum=0.0,
              maximum=60.0),
    Parameter('min_sightings', DEFAULTS.min_sightings, 'Consecutive target frames a track must be in before it is '
              "shot: a track seen once has no velocity yet, and a plant's first sightings come as it enters the "
              'view, where its aim point is the least sure.',
              minimum=1, maximum=100),
    Parameter('reconnect_max_s', DEFAULTS.reconnect_max_s, 'Longest wait between reconnection attempts (s).',
              minimum=0.1, maximum=60.0, read_only=True),
    Parameter('calibration_pulse_max_s', DEFAULTS.calibration_pulse_max_s, 'Longest beam pulse ~/calibration_beam '
              'grants in calibrating mode (s): the shortest that still spans a camera frame is the safest.',
              minimum=0.001, maximum=10.0),
]


def controller_settings(params: dict) -> ControllerSettings:
    """The controller's settings: the parameters of the same names, and the heartbeat as its step period."""
    names = [f.name for f in dataclasses.fields(ControllerSettings) if f.name != 'step_period_s']
    return ControllerSettings(step_period_s=params['heartbeat_period_s'], **{name: params[name] for name in names})


def target(msg: WeedTarget) -> Target:
    """The controller's view of one target or crop, in the laser frame."""
    return Target(msg.track_id, msg.score, np.array([msg.position_laser.x, msg.position_laser.y, msg.position_laser.z]),
                  np.array([msg.velocity.x, msg.velocity.y, msg.velocity.z]), msg.class_id, msg.label, msg.radius)


def target_frame(msg: WeedTargetArray) -> TargetFrame:
    """The controller's view of a targets message: its targets and its crops."""
    return TargetFrame(stamp_ns(msg.header), tuple(map(target, msg.targets)), tuple(map(target, msg.crops)))


class LaserDriverNode(LifecycleNode):
    def __init__(self) -> None:
        super().__init__('laser_driver')
        self.params = p = declare_parameters(self, PARAMETERS)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.diagnostics = NodeDiagnostics(self, hardware_id=p['port'])
        # Timeouts on the steady clock; prediction on the ROS clock, the time base of the targets' stamps.
        self.controller = ShotController(controller_settings(p), stamp_clock=lambda: self.get_clock().now().nanoseconds,
                                         report=self.diagnostics)
        self.device: LaserDevice | None = None
        self.status: DeviceStatus | None = None
        self.lifecycle_state = StateMsg.PRIMARY_STATE_UNCONFIGURED
        self.state_pub = self.create_publisher(LaserState, 'laser/state', publisher_qos())
        self.create_subscription(WeedTargetArray, 'weeds/targets', self.on_targets, publisher_qos())
        self.create_subscription(Bool, 'estop', self.on_estop, publisher_qos())
        self.create_service(SetBool, '~/arm', self.on_arm)
        self.create_service(SetBool, '~/calibrating', self.on_calibrating)
        self.create_service(CalibrationBeam, '~/calibration_beam', self.on_calibration_beam)
        # The heartbeat runs on the steady clock: under a replay's /clock (use_sim_time) the ROS
        # clock can stand still, and the device's watchdog must never see the link go quiet for it.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = self.create_timer(p['heartbeat_period_s'], self.tick, clock=steady)
        self.get_logger().info(f"laser driver for {p['port']}, {p['geometry']} geometry, policy {p['policy']}")
        # Reached from the first executor turn, not here: once armed, the heartbeat timer must
        # already be spinning, or the device's watchdog may trip before the node's first tick.
        self.start_timer = self.create_timer(0.0, self._reach_start_state, clock=steady)

    def _on_parameters_set(self, changes) -> None:
        self.params.update({c.name: c.value for c in changes})
        self.controller.settings = controller_settings(self.params)

    def _reach_start_state(self) -> None:
        self.start_timer.cancel()
        for transition in {'unconfigured': [], 'inactive': ['configure'],
                           'active': ['configure', 'activate']}[self.params['start_state']]:
            if getattr(self, f'trigger_{transition}')() != TransitionCallbackReturn.SUCCESS:
                raise StartupError(f"could not reach start_state {self.params['start_state']}: "
                                   f'{self.controller.fault[1]}')

    # --- lifecycle -------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        p = self.params
        try:
            self.device = LaserDevice(p['port'], baudrate=p['baudrate'], timeout_s=p['request_timeout_s'])
            self._connect()
        except (ValueError, DeviceError, OSError) as exc:
            self._close()
            # Nothing left to reconnect in the background: the next configure opens the port afresh.
            self.device = None
            self.controller.set_fault(LaserState.FAULT_LINK_LOST, f"cannot open the laser unit on {p['port']}: {exc}")
            return TransitionCallbackReturn.FAILURE
        self.lifecycle_state = StateMsg.PRIMARY_STATE_INACTIVE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if not self._arm():
            return TransitionCallbackReturn.FAILURE
        self.lifecycle_state = StateMsg.PRIMARY_STATE_ACTIVE
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._make_safe(self.controller.make_safe('deactivated'))
        self.lifecycle_state = StateMsg.PRIMARY_STATE_INACTIVE
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._make_safe(self.controller.make_safe('cleaned up'))
        self._close()
        self.lifecycle_state = StateMsg.PRIMARY_STATE_UNCONFIGURED
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._make_safe(self.controller.make_safe('shutting down'))
        self._close()
        self.lifecycle_state = StateMsg.PRIMARY_STATE_FINALIZED
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._make_safe(self.controller.make_safe('lifecycle error'))
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        # Ctrl-C and SIGTERM end here (node_main): the laser is switched off before the port closes.
        self._make_safe(self.controller.make_safe('node stopping'))
        self._close()
        super().destroy_node()

    # --- inputs ----------------------------------------------------------------------------
    def on_targets(self, msg: WeedTargetArray) -> None:
        self.diagnostics.count('target arrays in')
        self.controller.receive(target_frame(msg))

    def on_estop(self, msg: Bool) -> None:
        decision = self.controller.estop(bool(msg.data))
        if decision is not None:
            self._make_safe(decision)

    def on_arm(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if not request.data:
            self._make_safe(self.controller.make_safe('disarm requested'))
            response.success, response.message = True, 'disarmed'
        elif self.lifecycle_state != StateMsg.PRIMARY_STATE_ACTIVE:
            response.success, response.message = False, 'arming needs the active lifecycle state'
        else:
            response.success = self._arm()
            response.message = 'armed' if response.success else self.controller.fault[1]
        return response

    def on_calibrating(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        decision = self.controller.enter_calibration() if request.data else self.controller.leave_calibration()
        failure = self._stop_beam(decision)
        response.success = failure is None
        response.message = (('calibrating: no target is shot; aim and pulse through ~/calibration_beam' if request.data
                             else 'shooting: targets received from now on are shot')
                            if failure is None else f'mode changed, but the beam could not be switched off: {failure}')
        self.get_logger().info(response.message)
        return response

    def on_calibration_beam(self, request: CalibrationBeam.Request,
                            response: CalibrationBeam.Response) -> CalibrationBeam.Response:
        """Aim, pulse or beam off for the calibration; every refusal (the controller's or the device's) says why."""
        active = self.lifecycle_state == StateMsg.PRIMARY_STATE_ACTIVE
        try:
            status = self.device.status() if self.device is not None and self.device.is_open else None
            if request.command == CalibrationBeam.Request.AIM:
                decision = self.controller.calibration_aim(request.pan, request.tilt, status, active=active)
                response.settle_s = self.device.aim(*decision.angles)
                response.beam_from = self.get_clock().now().to_msg()
            elif request.command == CalibrationBeam.Request.PULSE:
                decision = self.controller.calibration_pulse(request.duration_s, status, active=active)
                sent_ns = self.get_clock().now().nanoseconds
                granted_s = self.device.fire(decision.duration_s)
                response.beam_from = self.get_clock().now().to_msg()
                response.beam_until = Time(nanoseconds=sent_ns + round(granted_s * 1e9)).to_msg()
                self.diagnostics.count('calibration pulses')
            elif request.command == CalibrationBeam.Request.OFF:
                self.controller.calibration_off(status)
                self.device.stop()
                response.beam_from = self.get_clock().now().to_msg()
            else:
                raise CalibrationRefused(f'unknown command {request.command} (AIM 0, PULSE 1, OFF 2)')
        except CalibrationRefused as exc:
            response.success, response.message = False, str(exc)
            return response
        except DeviceError as exc:   # the link's own failures are the heartbeat's to handle
            response.success, response.message = False, f'the laser unit: {exc}'
            return response
        response.success, response.message = True, 'done'
        return response

    # --- the control loop ------------------------------------------------------------------
    def tick(self) -> None:
        """Every heartbeat period: keep the link, read the status, carry out the controller's decision, report."""
        if self.device is not None:
            self._control()
        self._publish_state()

    def _control(self) -> None:
        if not self.device.is_open:
            self._carry_out(self.controller.step(None))   # a Reconnect once the back-off has passed
            return
        decision: Decision = None
        try:
            self.device.heartbeat()
            self.status = self.device.status()
            decision = self.controller.step(self.status, self.device.pending_faults(),
                                            active=self.lifecycle_state == StateMsg.PRIMARY_STATE_ACTIVE)
            self._carry_out(decision)
        except LINK_ERRORS as exc:
            self.controller.link_lost(f"serial link to {self.params['port']} lost: {exc}")
            self.status = None
            self._close()
        except DeviceRefused as exc:
            self.controller.refused(decision, str(exc), exc.code)
        except DeviceProtocolError as exc:
            self._make_safe(self.controller.protocol_error(f'the laser unit does not follow the protocol: {exc}'))

    def _carry_out(self, decision: Decision) -> None:
        if isinstance(decision, Aim):
            self.device.aim(*decision.angles)
            self.diagnostics.count('targets aimed')
        elif isinstance(decision, Fire):
            # Less than one heartbeat: waiting here lets the shot start when it is due, not at the next tick.
            time.sleep(decision.start_in_s)
            if any(decision.rates):
                self.device.sweep(decision.duration_s, *decision.rates)
                self.diagnostics.count('shots swept')
            else:
                self.device.fire(decision.duration_s)
            self.diagnostics.count('shots fired')
            self.diagnostics.latency(decision.stamp_ns)
        elif isinstance(decision, MakeSafe):
            self._make_safe(decision)
        elif isinstance(decision, Reconnect):
            self._reconnect()

    # --- device handling -------------------------------------------------------------------
    def _geometry(self, info) -> PanTiltGeometry | GalvoGeometry:
        """The pointing model, limited to the angles the device reports it can reach."""
        p = self.params
        limits = {'pan_offset': p['pan_offset'], 'tilt_offset': p['tilt_offset'], 'pan_limits': info.pan_limits,
                  'tilt_limits': info.tilt_limits}
        if p['geometry'] == 'galvo':
            return GalvoGeometry(p['mirror_separation_m'], **limits)
        return PanTiltGeometry(tilt_axis_offset_m=p['tilt_axis_offset_m'], **limits)

    def _connect(self) -> None:
        self.device.open()
        info = self.device.handshake()
        # A known state whatever the device was doing before (a short unplug keeps it armed).
        self.device.stop()
        self.device.disarm()
        self.status = self.device.status()
        self.controller.connected(self._geometry(info), info.slew_rate_rad_s)
        self.diagnostics.set_value('firmware', info.firmware)
        self.diagnostics.set_value('protocol', info.protocol_version)
        self.get_logger().info(f"laser unit on {self.params['port']}: {info.firmware}, protocol "
                               f'{info.protocol_version}, max on-time {info.max_on_time_s:g} s, '
                               f'heartbeat timeout {info.heartbeat_timeout_s:g} s')

    def _arm(self) -> bool:
        try:
            status = self.device.status() if self.device is not None and self.device.is_open else None
            if not self.controller.may_arm(status):
                return False
            self.device.arm()
        except DeviceError as exc:
            self.controller.set_fault(LaserState.FAULT_DEVICE, f'cannot arm: {exc}')
            return False
        self.controller.armed()
        self.get_logger().info('armed')
        return True

    def _stop_beam(self, decision: StopBeam) -> str | None:
        """Laser off, staying armed; None once done, else why not (a failed link is then the heartbeat's)."""
        if self.device is None or not self.device.is_open:
            return None
        try:
            self.device.stop()
        except DeviceError as exc:
            self.get_logger().error(f'could not switch the laser off ({decision.reason}): {exc}')
            return str(exc)
        return None

    def _make_safe(self, decision: MakeSafe) -> None:
        """Laser off and disarmed, as far as the link allows (the device's watchdog covers the rest)."""
        if self.device is None or not self.device.is_open:
            return
        try:
            self.device.stop()
            self.device.disarm()
            self.get_logger().info(f'laser off and disarmed: {decision.reason}')
        except DeviceError as exc:
            self.get_logger().error(f'could not switch the laser off ({decision.reason}): {exc}; '
                                    "the device's heartbeat watchdog will")

    def _reconnect(self) -> None:
        try:
            self._connect()
        except (DeviceError, OSError) as exc:
            self.controller.connect_failed()
            self.diagnostics.count('reconnect attempts')
            self.diagnostics.set_value('last reconnect error', str(exc))
            return
        # Back, and disarmed (_connect sees to it even if the device kept its state): arming again is
        # the operator's call.
        self.get_logger().info('laser unit reconnected (disarmed; arm through ~/arm or re-activate)')

    def _close(self) -> None:
        if self.device is not None:
            self.device.close()

    def _publish_state(self) -> None:
        fault_code, fault_text = self.controller.fault
        msg = LaserState(lifecycle_state=self.lifecycle_state, fault_code=fault_code, fault_text=fault_text)
        msg.header.stamp = self.get_clock().now().to_msg()
        status = self.status
        if status is not None:
            msg.armed, msg.firing = status.armed, status.firing
            msg.pan, msg.tilt = float(status.pan), float(status.tilt)
        if self.controller.aiming_at is not None:
            msg.has_target, msg.target_id = True, self.controller.aiming_at
        self.state_pub.publish(msg)
        self.diagnostics.set_value('armed', msg.armed)
        self.diagnostics.set_value('lifecycle state', self.lifecycle_state)


main = main_for(LaserDriverNode)
