"""The weedbot pipeline as a graph: the replay graph file, adapted to a run's options.

`config/replay.graph.yaml` is the one description of the node graph (bag player → frame
gate → detector → disparity → WLS → localizer → laser driver, with the report, monitor and
recorder). The main command, the pipeline benchmark and the evaluation report start it
through `pipeline_graph`, which changes only what a run asks for: a camera node in place of
the player (`live`: the OAK-D-SR, or another such as the simulator's), a real laser unit in
place of its simulator, the disparity backend, the robot's keep-newest QoS and one-frame-at-
a-time gate instead of the replay's lossless ones (both in `lossless.yaml`), per-node
parameter overrides, and the live view's nodes (`view`: `config/view.graph.yaml`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
from typing import Any

from ament_index_python.packages import get_package_share_directory

from weed_common.ament import find_executable
from weed_graph.config import GraphConfig, load_graph, NodeSpec

PLAYER = 'bag_player'
RECORDER = 'bag_recorder'
CAMERA = 'camera'
LASER_SIMULATOR = 'laser_device'
LASER_DRIVER = 'laser_driver'
FRAME_GATE = 'frame_gate'
BACKENDS = ('sgbm', 'raft')
# The frame gate's release timeouts per disparity backend. Each must outlast the disparity stage's
# slowest pass on a busy CPU, or the gate lets the next frame in while the stage still works, and the
# stage (which keeps only its newest input) drops the one that waited: RAFT-Stereo's CPU pass takes
# several times the gate's defaults, which are meant for SGBM.
GATE_RELEASE_BY_BACKEND: dict[str, dict[str, float]] = {
    'sgbm': {},
    'raft': {'first_stages_release_after_s': 60.0, 'release_after_s': 120.0},
}
# The camera node's outputs go to the frame gate, which forwards admitted captures to /stereo/...
# (the bag player gets the same remaps in the graph file).
# The main job's bag, relative to the workspace root.
DEFAULT_BAG = 'bags/sim_static_300mm'
# The live view's subscriptions to the frame gate's outputs (live_view: the left image and its camera_info).
# The gate counts every subscriber of an output before it opens, so with the view it must count these too:
# otherwise the view's would stand in for a slow starter's and the first frames would miss that stage.
VIEW_GATE_SUBSCRIBERS = {'left_image': 1, 'left_info': 1}
# The topics that carry images (the camera's, the pipeline's, the live view's), camera_infos aside. A robot at
# work records their headers alone (each frame's stamp and receipt time) unless asked for the images:
# compressing 40 MB a second would take a core of its CPU, and its disk.
IMAGE_TOPICS = r'^/(camera|stereo|view)/(?!.*camera_info$)'
CAMERA_REMAPS = [(f'stereo/{topic}', f'/camera/{topic}')
                 for topic in ('left/image_rect', 'right/image_rect', 'left/camera_info', 'right/camera_info')]


def workspace_root() -> Path:
    """The checkout the ./ws wrapper runs in (relative bag and output paths start there)."""
    return Path(os.environ.get('WEEDBOT_ROOT', Path.cwd()))


def replay_graph_file() -> Path:
    return Path(get_package_share_directory('weed_bringup')) / 'config' / 'replay.graph.yaml'


def view_graph_file() -> Path:
    return Path(get_package_share_directory('weed_bringup')) / 'config' / 'view.graph.yaml'


@dataclass(frozen=True)
class CameraSource:
    """A camera node that publishes what the OAK-D-SR camera node publishes (`stereo/...`)."""

    package: str = 'stereo_depth'
    executable: str = 'camera_node'
    parameters: dict[str, Any] = field(default_factory=dict)
    arguments: tuple[str, ...] = ()   # its command line before the ROS arguments


OAK_D_SR = CameraSource()


@dataclass(frozen=True)
class PipelineOptions:
    """What one run of the pipeline graph needs."""

    output: Path
    bag: Path | None = None            # None: a camera instead of a bag (`camera`)
    camera: CameraSource = OAK_D_SR    # the camera of a live run
    rate: float = 1.0                  # playback speed factor of the bag
    backend: str = 'sgbm'              # the disparity node's backend
    detector_weights: str = ''         # the detector node's weights: a shipped short name or a file; '' its default
    # A replay shows every frame (reliable, 10 deep); on the robot, and in the benchmark, each
    # image subscriber keeps only the newest frame, so a slow stage drops frames instead of
    # queueing them.
    lossless: bool = True
    # A real laser unit's serial port instead of the simulated unit. Its driver then starts
    # configured but inactive: someone activates and arms it on purpose, never a replay.
    laser_port: str | None = None
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)   # node name -> parameters
    # The live view: the annotated image on view/annotated and the Foxglove bridge serving it (the
    # pipeline starts without waiting for a client to connect).
    view: bool = False
    # A bag played as a camera would: read into memory first, each frame stamped with the wall clock as
    # it is played, every node on the wall clock (no /clock): what the nodes cost on the robot, for a
    # benchmark. The replay otherwise runs on the bag's stamps and its /clock.
    wall_clock: bool = False
    # The recorder's images whole (a replay's, for looking at later) or their headers alone (IMAGE_TOPICS).
    record_images: bool = True

    @property
    def live(self) -> bool:
        return self.bag is None


def pipeline_graph(options: PipelineOptions) -> GraphConfig:
    """The replay graph with `options` applied; raises GraphConfigError for a bad graph file."""
    if options.backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {options.backend!r}")
    os.environ.update(WEEDBOT_BAG=str(options.bag.resolve()) if options.bag else '',
                      WEEDBOT_OUTPUT=str(options.output.resolve()), WEEDBOT_RATE=str(options.rate))
    graph = load_graph(replay_graph_file())
    if options.view:
        graph.nodes += load_graph(view_graph_file()).nodes
        gate = graph.node(FRAME_GATE).parameters
        for stream, count in VIEW_GATE_SUBSCRIBERS.items():
            gate[f'expect_subscribers.{stream}'] = gate.get(f'expect_subscribers.{stream}', 0) + count
    if options.live:
        graph.nodes = [camera_node(n, options.camera) if n.name == PLAYER else n for n in graph.nodes]
        for node in graph.nodes:
            node.parameters['use_sim_time'] = False   # stamps come from the camera's clock
    if options.wall_clock and not options.live:
        player = graph.node(PLAYER)
        player.arguments = without_option(player.arguments, '--clock') + ['--restamp-now', '--preload']
        for node in graph.nodes:
            node.parameters['use_sim_time'] = False
    if not options.record_images:
        graph.node(RECORDER).arguments += ['--headers-only', IMAGE_TOPICS]
    if options.laser_port:
        graph.nodes = [n for n in graph.nodes if n.name != LASER_SIMULATOR]
        driver = graph.node(LASER_DRIVER)
        driver.parameters.pop('stale_after_s', None)   # the node's own default, meant for the camera's rate
        driver.parameters.update(port=options.laser_port, start_state='inactive')
    if not options.lossless:
        for node in graph.nodes:
            node.parameter_files = [f for f in node.parameter_files if f.name != 'lossless.yaml']
    graph.node('disparity').parameters['backend'] = options.backend
    graph.node(FRAME_GATE).parameters.update(GATE_RELEASE_BY_BACKEND[options.backend])
    if options.detector_weights:
        graph.node('detector').parameters['weights'] = options.detector_weights
    for name, parameters in options.overrides.items():
        graph.node(name).parameters.update(parameters)
    return graph


def without_option(arguments: list[str], option: str) -> list[str]:
    """A command line without `option` and the one value that follows it."""
    if option not in arguments:
        return list(arguments)
    at = arguments.index(option)
    return arguments[:at] + arguments[at + 2:]


def node_parameter(text: str) -> tuple[str, str, Any]:
    """A command line's 'NODE.NAME=VALUE' as (node, name, value), the value parsed as YAML (argparse type).

    The tools that start the pipeline take these as --param, into PipelineOptions.overrides.
    """
    import argparse

    import yaml

    target, sep, value = text.partition('=')
    node, dot, name = target.partition('.')
    if not (sep and dot and node and name):
        raise argparse.ArgumentTypeError(f'{text!r}: expected NODE.NAME=VALUE')
    return node, name, yaml.safe_load(value)


def overrides_from(parameters: list[tuple[str, str, Any]],
                   into: dict[str, dict[str, Any]] | None = None) -> dict[str, dict[str, Any]]:
    """`node_parameter` results as PipelineOptions.overrides, over those already in `into`."""
    overrides = into if into is not None else {}
    for node, name, value in parameters:
        overrides.setdefault(node, {})[name] = value
    return overrides


def camera_node(player: NodeSpec, camera: CameraSource = OAK_D_SR) -> NodeSpec:
    """A camera node in the player's place: it publishes the same topics, to the frame gate.

    When it ends (the OAK-D-SR's without a device, with a message saying so; the simulator's at the end
    of its run), the graph stops with it.
    """
    return NodeSpec(name=CAMERA, package=camera.package, executable=camera.executable,
                    path=find_executable(camera.package, camera.executable), on_exit='shutdown',
                    max_restarts=0, shutdown_order=player.shutdown_order, parameters=dict(camera.parameters),
                    arguments=list(camera.arguments), remappings=list(CAMERA_REMAPS))
