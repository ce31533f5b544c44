"""Laser driver: a lifecycle node that points the laser unit at weed targets over a serial line.

States (lifecycle_msgs): unconfigured -> configure (port opened, handshake, device alive) ->
inactive -> activate (armed, only while the device reports the interlock closed) -> active.
The device itself enforces the safety (heartbeat watchdog, maximum on-time, interlock, e-stop,
no firing while moving or disarmed); this node only requests, and disarms on deactivate, on
shutdown, on any device fault, on `estop` (std_msgs/Bool true), on a lost link and when the
target data goes stale. Once disarmed for any reason other than a transition, it re-arms only
through `~/arm` (std_srvs/SetBool) or deactivate + activate.

While active and armed it takes `weeds/targets`, chooses one target (`policy`), predicts a
moving target to the moment the shot will start (its velocity, the frame's age and the slew
time), aims, waits for the axes to settle, fires for `dwell_s` and marks the track as shot.
It publishes `laser/state` (weed_msgs/LaserState) every heartbeat and /diagnostics. On a lost
serial link it reports FAULT_LINK_LOST with the laser off and reconnects with back-off.
"""
from __future__ import annotations

import time

import numpy as np
from lifecycle_msgs.msg import State as StateMsg
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from std_msgs.msg import Bool
from std_srvs.srv import SetBool

from laser_driver.device import (DeviceError, DeviceProtocolError, DeviceRefused, DeviceStatus, DeviceTimeout,
                                 LaserDevice, LinkLost)
from laser_driver.geometry import GalvoGeometry, OutOfReach, PanTiltGeometry
from laser_driver.targeting import POLICIES, Candidate, choose, predict, shot_middle_ns
from weed_common.diagnostics import NodeDiagnostics
from weed_common.node_main import StartupError, main_for
from weed_common.parameters import Parameter, declare_parameters
from weed_common.qos import publisher_qos
from weed_common.sync import stamp_ns
from weed_msgs.msg import LaserState, WeedTargetArray

LINK_ERRORS = (LinkLost, DeviceTimeout)
PARAMETERS = [
    Parameter('port', '/dev/ttyACM0', 'Serial device of the laser unit (a symlink such as '
              '/dev/serial/by-id/... survives re-plugging).', read_only=True),
    Parameter('baudrate', 115200, 'Serial speed (bit/s).', minimum=1200, maximum=4_000_000, read_only=True),
    Parameter('request_timeout_s', 0.2, 'Wait for each reply before a retry (s).', minimum=0.01, maximum=5.0,
              read_only=True),
    Parameter('heartbeat_period_s', 0.1, 'Heartbeat and status poll period (s); must be well under the '
              "device's heartbeat timeout.", minimum=0.01, maximum=5.0, read_only=True),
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
    Parameter('policy', 'shortest_path', 'Which target next: highest_score, nearest (least slew) or '
              'shortest_path (least total slew over all current targets).', choices=list(POLICIES)),
    Parameter('dwell_s', 0.2, 'Laser on-time per target (s); the device caps it at its own maximum.',
              minimum=0.001, maximum=10.0),
    Parameter('predict', True, 'Aim a moving target where it will be when the shot starts.'),
    Parameter('settle_timeout_s', 0.5, 'Give up a target whose axes have not settled in this time (s).',
              minimum=0.01, maximum=10.0),
    Parameter('stale_after_s', 0.5, 'Target data older than this disarms the laser (s).', minimum=0.01,
              maximum=60.0),
    Parameter('reconnect_max_s', 4.0, 'Longest wait between reconnection attempts (s).', minimum=0.1,
              maximum=60.0, read_only=True),
]


class LaserDriverNode(LifecycleNode):
    def __init__(self) -> None:
        super().__init__('laser_driver')
        self.params = p = declare_parameters(self, PARAMETERS)
        self.add_post_set_parameters_callback(lambda changes: self.params.update({c.name: c.value for c in changes}))
        self.diagnostics = NodeDiagnostics(self, hardware_id=p['port'])
        self.device: LaserDevice | None = None
        self.geometry: PanTiltGeometry | GalvoGeometry | None = None   # built with the device's limits
        self.slew_rate = 1.0                 # rad/s, from the handshake
        self.status: DeviceStatus | None = None
        self.lifecycle_state = StateMsg.PRIMARY_STATE_UNCONFIGURED
        self.fault = (LaserState.FAULT_NONE, '')
        self.estop = False
        self.targets: WeedTargetArray | None = None
        self.targets_received = 0.0          # monotonic time of the last targets message
        self.shot: set[int] = set()
        self.shot_plan: tuple[Candidate, float] | None = None   # target being aimed at, and since when
        self.firing_until = 0.0
        self.reconnect_delay = 0.5
        self.next_reconnect = 0.0
        self.state_pub = self.create_publisher(LaserState, 'laser/state', publisher_qos())
        self.create_subscription(WeedTargetArray, 'weeds/targets', self.on_targets, publisher_qos())
        self.create_subscription(Bool, 'estop', self.on_estop, publisher_qos())
        self.create_service(SetBool, '~/arm', self.on_arm)
        # The heartbeat runs on the steady clock: under a replay's /clock (use_sim_time) the ROS
        # clock can stand still, and the device's watchdog must never see the link go quiet for it.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = self.create_timer(p['heartbeat_period_s'], self.tick, clock=steady)
        self.get_logger().info(f"laser driver for {p['port']}, {p['geometry']} geometry, policy {p['policy']}")
        # Reached from the first executor turn, not here: once armed, the heartbeat timer must
        # already be spinning, or the device's watchdog may trip before the node's first tick.
        self.start_timer = self.create_timer(0.0, self._reach_start_state, clock=steady)

    def _reach_start_state(self) -> None:
        self.start_timer.cancel()
        for transition in {'unconfigured': [], 'inactive': ['configure'],
                           'active': ['configure', 'activate']}[self.params['start_state']]:
            if getattr(self, f'trigger_{transition}')() != TransitionCallbackReturn.SUCCESS:
                raise StartupError(f"could not reach start_state {self.params['start_state']}: {self.fault[1]}")

    # --- lifecycle -------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        p = self.params
        try:
            self.device = LaserDevice(p['port'], baudrate=p['baudrate'], timeout_s=p['request_timeout_s'])
            self._connect()
        except (ValueError, DeviceError, OSError) as exc:
            self._close()
            self._set_fault(LaserState.FAULT_LINK_LOST, f"cannot open the laser unit on {p['port']}: {exc}")
            return TransitionCallbackReturn.FAILURE
        self.lifecycle_state = StateMsg.PRIMARY_STATE_INACTIVE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if not self._arm():
            return TransitionCallbackReturn.FAILURE
        self.lifecycle_state = StateMsg.PRIMARY_STATE_ACTIVE
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._make_safe('deactivated')
        self.lifecycle_state = StateMsg.PRIMARY_STATE_INACTIVE
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._make_safe('cleaned up')
        self._close()
        self.lifecycle_state = StateMsg.PRIMARY_STATE_UNCONFIGURED
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._make_safe('shutting down')
        self._close()
        self.lifecycle_state = StateMsg.PRIMARY_STATE_FINALIZED
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._make_safe('lifecycle error')
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        # Ctrl-C and SIGTERM end here (node_main): the laser is switched off before the port closes.
        self._make_safe('node stopping')
        self._close()
        super().destroy_node()

    # --- inputs ----------------------------------------------------------------------------
    def on_targets(self, msg: WeedTargetArray) -> None:
        self.diagnostics.count('target arrays in')
        self.targets = msg
        self.targets_received = time.monotonic()

    def on_estop(self, msg: Bool) -> None:
        if msg.data and not self.estop:
            self._make_safe('e-stop pressed')
            self._set_fault(LaserState.FAULT_ESTOP, 'e-stop topic pressed: disarmed')
        self.estop = bool(msg.data)

    def on_arm(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if not request.data:
            self._make_safe('disarm requested')
            response.success, response.message = True, 'disarmed'
        elif self.lifecycle_state != StateMsg.PRIMARY_STATE_ACTIVE:
            response.success, response.message = False, 'arming needs the active lifecycle state'
        else:
            response.success = self._arm()
            response.message = 'armed' if response.success else self.fault[1]
        return response

    # --- the control loop ------------------------------------------------------------------
    def tick(self) -> None:
        """Every heartbeat period: keep the link, read the status, run the shot state machine, report."""
        if self.device is None:
            self._publish_state()
            return
        if not self.device.is_open:
            self._reconnect()
            self._publish_state()
            return
        try:
            self.device.heartbeat()
            self.status = self.device.status()
            self._check_faults()
            if self.lifecycle_state == StateMsg.PRIMARY_STATE_ACTIVE and self.status.armed:
                self._engage()
        except LINK_ERRORS as exc:
            self._link_lost(exc)
        except DeviceRefused as exc:
            self.diagnostics.error('refused', f'the laser unit refused a request: {exc}')
            self.shot_plan = None
        except DeviceProtocolError as exc:
            self._make_safe('protocol error')
            self._set_fault(LaserState.FAULT_PROTOCOL, f'the laser unit does not follow the protocol: {exc}')
        self._publish_state()

    def _engage(self) -> None:
        now = time.monotonic()
        if now < self.firing_until:
            return
        if self.targets is None or now - self.targets_received > self.params['stale_after_s']:
            if self.targets is not None:
                self._make_safe('target data stale')
                self.diagnostics.error('stale targets', f"no targets for {self.params['stale_after_s']} s: disarmed")
            return
        if self.shot_plan is None:
            self._plan_shot()
            return
        candidate, aimed_at = self.shot_plan
        if self.status.moving:
            if now - aimed_at > self.params['settle_timeout_s']:
                self.diagnostics.error('settle timeout', f'target {candidate.track_id}: axes did not settle')
                self.shot_plan = None
            return
        self.device.fire(self.params['dwell_s'])
        self.firing_until = now + self.params['dwell_s']
        self.shot.add(candidate.track_id)
        self.shot_plan = None
        self.diagnostics.count('shots fired')
        self.diagnostics.latency(candidate.stamp_ns)

    def _plan_shot(self) -> None:
        pointing = (self.status.pan, self.status.tilt)
        now_ns = self.get_clock().now().nanoseconds
        candidates = []
        for target in self.targets.targets:
            if target.track_id in self.shot:
                continue
            position = np.array([target.position_laser.x, target.position_laser.y, target.position_laser.z])
            velocity = np.array([target.velocity.x, target.velocity.y, target.velocity.z])
            try:
                candidates.append(self._candidate(target, position, velocity, stamp_ns(self.targets.header),
                                                  now_ns, pointing))
            except OutOfReach as exc:
                self.diagnostics.count('targets out of reach')
                self.diagnostics.set_value('last out of reach', str(exc))
        chosen = choose(candidates, self.params['policy'], pointing)
        if chosen is not None:
            self.device.aim(*chosen.angles)
            self.shot_plan = (chosen, time.monotonic())
            self.diagnostics.count('targets aimed')

    def _candidate(self, target, position, velocity, stamp, now_ns: int, pointing) -> Candidate:
        """A target with the angles of where it will be in the middle of the shot (predicted) or was seen."""
        angles = self.geometry.angles_for(position)
        if self.params['predict'] and np.any(velocity):
            # Overhead: one heartbeat period until the driver sees the axes settled and fires.
            middle_ns = shot_middle_ns(now_ns, pointing, angles, self.slew_rate, self.params['heartbeat_period_s'],
                                       self.params['dwell_s'])
            angles = self.geometry.angles_for(predict(position, velocity, stamp, middle_ns))
        return Candidate(target.track_id, target.score, position, velocity, stamp, angles)

    # --- device handling -------------------------------------------------------------------
    def _geometry(self, info) -> PanTiltGeometry | GalvoGeometry:
        """The pointing model, limited to the angles the device reports it can reach."""
        p = self.params
        limits = dict(pan_offset=p['pan_offset'], tilt_offset=p['tilt_offset'], pan_limits=info.pan_limits,
                      tilt_limits=info.tilt_limits)
        if p['geometry'] == 'galvo':
            return GalvoGeometry(p['mirror_separation_m'], **limits)
        return PanTiltGeometry(tilt_axis_offset_m=p['tilt_axis_offset_m'], **limits)

    def _connect(self) -> None:
        self.device.open()
        info = self.device.handshake()
        # A known state whatever the device was doing before (a short unplug keeps it armed).
        self.device.stop()
        self.device.disarm()
        self.slew_rate = info.slew_rate_rad_s
        self.geometry = self._geometry(info)
        self.status = self.device.status()
        self.reconnect_delay = 0.5
        self.diagnostics.set_value('firmware', info.firmware)
        self.diagnostics.set_value('protocol', info.protocol_version)
        self.get_logger().info(f"laser unit on {self.params['port']}: {info.firmware}, protocol "
                               f'{info.protocol_version}, max on-time {info.max_on_time_s:g} s, '
                               f'heartbeat timeout {info.heartbeat_timeout_s:g} s')

    def _arm(self) -> bool:
        if self.device is None or not self.device.is_open:
            self._set_fault(LaserState.FAULT_LINK_LOST, 'cannot arm: the laser unit is not connected')
            return False
        if self.estop:
            self._set_fault(LaserState.FAULT_ESTOP, 'cannot arm: the e-stop topic is pressed')
            return False
        try:
            status = self.device.status()
            if not status.interlock_closed:
                self._set_fault(LaserState.FAULT_INTERLOCK_OPEN, 'cannot arm: the interlock is open')
                return False
            self.device.arm()
        except DeviceError as exc:
            self._set_fault(LaserState.FAULT_DEVICE, f'cannot arm: {exc}')
            return False
        self.fault = (LaserState.FAULT_NONE, '')
        self.shot.clear()
        self.targets = None   # only targets measured after arming count
        self.get_logger().info('armed')
        return True

    def _make_safe(self, reason: str) -> None:
        """Laser off and disarmed, as far as the link allows (the device's watchdog covers the rest)."""
        self.shot_plan = None
        self.firing_until = 0.0
        if self.device is None or not self.device.is_open:
            return
        try:
            self.device.stop()
            self.device.disarm()
            self.get_logger().info(f'laser off and disarmed: {reason}')
        except DeviceError as exc:
            self.get_logger().error(f'could not switch the laser off ({reason}): {exc}; '
                                    "the device's heartbeat watchdog will")

    def _check_faults(self) -> None:
        for code, text in self.device.pending_faults():
            self._make_safe(f'device fault {code}')
            self._set_fault(code, f'device fault: {text}')
        if self.status.fault_code != LaserState.FAULT_NONE and self.status.fault_code != self.fault[0]:
            self._make_safe(f'device fault {self.status.fault_code}')
            self._set_fault(self.status.fault_code, f'device reports: {self.status.fault_text}')

    def _set_fault(self, code: int, text: str) -> None:
        self.fault = (code, text)
        self.diagnostics.error(f'fault {code}', text)

    def _link_lost(self, exc: Exception) -> None:
        self._set_fault(LaserState.FAULT_LINK_LOST, f"serial link to {self.params['port']} lost: {exc}")
        self.status = None
        self.shot_plan = None
        self._close()
        self.next_reconnect = time.monotonic() + self.reconnect_delay

    def _reconnect(self) -> None:
        if time.monotonic() < self.next_reconnect:
            return
        try:
            self._connect()
        except (DeviceError, OSError) as exc:
            self.reconnect_delay = min(2 * self.reconnect_delay, self.params['reconnect_max_s'])
            self.next_reconnect = time.monotonic() + self.reconnect_delay
            self.diagnostics.count('reconnect attempts')
            self.diagnostics.set_value('last reconnect error', str(exc))
            return
        # Back, and disarmed (_connect sees to it even if the device kept its state): arming again is
        # the operator's call.
        self.fault = (LaserState.FAULT_NONE, '')
        self.get_logger().info('laser unit reconnected (disarmed; arm through ~/arm or re-activate)')

    def _close(self) -> None:
        if self.device is not None:
            self.device.close()

    def _publish_state(self) -> None:
        msg = LaserState(lifecycle_state=self.lifecycle_state, fault_code=self.fault[0], fault_text=self.fault[1])
        msg.header.stamp = self.get_clock().now().to_msg()
        status = self.status
        if status is not None:
            msg.armed, msg.firing = status.armed, status.firing
            msg.pan, msg.tilt = float(status.pan), float(status.tilt)
        if self.shot_plan is not None:
            msg.has_target, msg.target_id = True, self.shot_plan[0].track_id
        self.state_pub.publish(msg)
        self.diagnostics.set_value('armed', msg.armed)
        self.diagnostics.set_value('lifecycle state', self.lifecycle_state)


main = main_for(LaserDriverNode)
