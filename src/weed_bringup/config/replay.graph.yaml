# The main job's graph: replay a bag through the whole pipeline, print and draw the weed
# targets, point the (simulated) laser unit at them, record everything.
# `./ws main` fills WEEDBOT_BAG, WEEDBOT_OUTPUT and WEEDBOT_RATE; by hand:
#   WEEDBOT_BAG=bags/sim_static_300mm WEEDBOT_OUTPUT=/tmp/out ./ws graph $(./ws python -c \
#     "from ament_index_python import get_package_share_directory as s; print(s('weed_bringup'))")/config/replay.graph.yaml
# A replay shows every frame, whatever the CPU load (lossless.yaml: reliable queues the gate cannot
# overfill, captures waiting in the gate, stage outputs kept for late subscribers), where on the robot
# the image subscribers keep only the newest frame and the gate admits a frame once the detector and
# the disparity node are free (pipeline.py leaves lossless.yaml out there).
# The source (player or camera) publishes /camera/...; the frame gate forwards admitted captures to
# /stereo/..., what the pipeline reads.
shutdown_timeout: 10.0
# Every node runs on the replay's clock (the player's /clock): ages since capture and the laser's
# prediction of moving targets then refer to the bag's stamps, not to today's date. The player
# (which makes that clock) and the recorder (which stamps what it receives) keep the wall clock.
parameters: [{use_sim_time: true}]
nodes:
  - name: bag_player
    package: weed_bag
    executable: bag
    # The camera's topics go to the frame gate (/camera/...); the bag's other topics (ground truth)
    # play under their own names. Waits for its subscribers: on the camera's topics the topic monitor
    # (at once) and the gate, which subscribes only once the slowest starters behind it are there (its
    # expect_subscribers); on the others one (the recorder, or the monitor). Then 1.5 s more for the
    # nodes' connections among themselves, which the replays in robot mode (pipeline-bench, faults,
    # soak: volatile topics) need for their first frames; a lossless replay does not depend on it
    # (lossless.yaml keeps each stage's outputs for a subscriber that matches late). After the last
    # frame it stays until the localizer has published that frame's targets (at most 60 s), then 2 s
    # more for the laser to shoot them.
    arguments: [play, $(env WEEDBOT_BAG),
                --remap, '/stereo/left/image_rect:=/camera/left/image_rect',
                '/stereo/right/image_rect:=/camera/right/image_rect',
                '/stereo/left/camera_info:=/camera/left/camera_info',
                '/stereo/right/camera_info:=/camera/right/camera_info',
                --wait-for-subscribers, '60', --delay, '1.5',
                --expect-subscribers, '/camera/left/image_rect:=2', '/camera/right/image_rect:=2',
                '/camera/left/camera_info:=2', '/camera/right/camera_info:=2',
                --hold, '60', --hold-until, '/weeds/targets:=/stereo/left/image_rect', --hold-grace, '2',
                --clock, '50',
                --rate, $(env WEEDBOT_RATE 1.0), --no-progress]
    parameters: [{use_sim_time: false}]
    on_exit: shutdown          # the graph ends when the bag (and its hold) does
    shutdown_order: 10
  # Admission control: forwards a capture to /stereo/... only while the pipeline has room for it, so
  # that detector and disparity work on the same frame (each keeps only its newest one on the robot).
  # It opens once the slow starters subscribe: the left image's consumers are the detector, disparity,
  # WLS, localizer, report and recorder; the right image's the disparity node and the recorder; the
  # left camera_info's the disparity node, localizer, report and recorder; the right one's the
  # disparity node and the recorder; and each has the topic monitor (its topic_regex takes /stereo/).
  # (Counted without the monitor, the gate opened before the disparity node had subscribed: seen in the
  # fault runs of fault_cli, whose first frame then never came out.)
  - name: frame_gate
    package: weed_bringup
    executable: frame_gate
    parameters: [lossless.yaml, {expect_subscribers.left_image: 7, expect_subscribers.right_image: 3,
                                 expect_subscribers.left_info: 5, expect_subscribers.right_info: 3}]
  # Detector and disparity run side by side: one torch thread each. With two each on a 2-core
  # machine they fight for the cores (measured with pipeline-bench: the detector took 3-4.8 s a
  # frame at 1280x800 with 2 threads, 150-180 ms with 1).
  - name: detector
    package: weed_detector
    executable: detector_node
    remappings: {image: /stereo/left/image_rect}
    parameters: [lossless.yaml, {threads: 1}]
  - name: disparity
    package: stereo_depth
    executable: disparity_node
    parameters: [lossless.yaml, {threads: 1}]
  - name: wls_refiner
    package: wls_refiner
    executable: wls_refiner_node
    parameters: [lossless.yaml]
  - name: localizer
    package: localizer
    executable: localizer_node
    parameters: [lossless.yaml]
  # The static TF tree on /tf_static (base_link -> camera optical frame -> laser frame), from the hand-eye
  # file the localizer reads, so RViz, Foxglove and tf2 place the targets; latched (transient local), so
  # the recorder and any later subscriber get it.
  - name: tf_publisher
    package: localizer
    executable: tf_publisher
  - name: laser_device
    package: laser_driver
    executable: laser-device-sim
    arguments: [--link, $(env WEEDBOT_OUTPUT)/laser0]
    shutdown_order: 90         # after the driver, which switches the laser off on its way out
  - name: laser_driver
    package: laser_driver
    executable: laser_driver_node
    # A replay on a 2-core CPU takes about a second a frame: targets are stale only after 3 s here.
    parameters: [{port: $(env WEEDBOT_OUTPUT)/laser0, start_state: active, stale_after_s: 3.0}]
    # Restarted after a crash it comes up configured but inactive (disarmed): the laser fires again only
    # once someone activates it (lifecycle change_state), never because the runner brought it back.
    restart_parameters: {start_state: inactive}
    shutdown_order: 0          # the laser goes first
  - name: weeds_report
    package: weed_bringup
    executable: weeds_report
    parameters: [lossless.yaml, {output_dir: $(env WEEDBOT_OUTPUT)/annotated}]
  - name: topic_monitor
    package: weed_bringup
    executable: topic_monitor
    parameters: [topic_monitor.yaml]
    shutdown_order: 50
  - name: bag_recorder
    package: weed_bag
    executable: bag
    # Not the camera's topics: the admitted frames are on /stereo/..., in a lossless replay every one.
    arguments: [record, --all, --exclude, '^/camera/', --output, $(env WEEDBOT_OUTPUT)/bag, --no-progress]
    parameters: [{use_sim_time: false}]
    shutdown_order: 100        # last, so it records what the others publish while stopping
