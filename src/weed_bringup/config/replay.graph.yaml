# The main job's graph: replay a bag, watch its topics, record everything.
# `./ws main` fills WEEDBOT_BAG and WEEDBOT_OUTPUT; run it by hand with
#   WEEDBOT_BAG=bags/cones_stereo WEEDBOT_OUTPUT=/tmp/out ./ws graph $(./ws python -c \
#     "from ament_index_python import get_package_share_directory as s; print(s('weed_bringup'))")/config/replay.graph.yaml
shutdown_timeout: 10.0
nodes:
  - name: bag_player
    package: weed_bringup
    executable: bag
    arguments: [play, $(env WEEDBOT_BAG), --wait-for-subscribers, '10', --rate, $(env WEEDBOT_RATE 1.0), --no-progress]
    on_exit: shutdown          # the graph ends when the bag does
    shutdown_order: 0
  - name: topic_monitor
    package: weed_bringup
    executable: topic_monitor
    parameters: [topic_monitor.yaml]
    shutdown_order: 50
  - name: bag_recorder
    package: weed_bringup
    executable: bag
    arguments: [record, --all, --output, $(env WEEDBOT_OUTPUT)/bag, --no-progress]
    shutdown_order: 100        # last, so it records what the others publish while stopping
