# The live view's nodes, added to the pipeline graph by `./ws main --view` (weed_bringup.pipeline):
# the annotated left image on view/annotated and the Foxglove bridge serving it, with the targets,
# markers, poses, laser state, diagnostics and static TF, on ws://127.0.0.1:8765.
# Open config/foxglove_layout.json in Foxglove to see them laid out.
# They run on the pipeline's clock: the replay's (its /clock), or the camera's on the robot.
parameters: [{use_sim_time: true}]
nodes:
  - name: live_view
    package: weed_bringup
    executable: live_view
    parameters: [live_view.yaml]
  - name: foxglove_bridge
    package: weed_bringup
    executable: foxglove_bridge
    parameters: [foxglove_bridge.yaml]
    shutdown_order: 40         # before the monitor and the recorder, like any viewer
