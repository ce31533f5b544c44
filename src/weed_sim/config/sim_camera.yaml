# The simulator camera node (weed_sim sim_camera_node): a field bed moving under the simulated
# OAK-D-SR in real time, publishing what the OAK-D-SR camera node publishes plus the bed's truth.
sim_camera:
  ros__parameters:
    # The bed, its light and the sensor noise; the field trial's own seeds, never a data-set scene.
    seed: 1
    # Speed of the bed along world +x (m/s, 0-1); 0 = a static bed.
    speed_m_s: 0.05
    # Bed time the camera films, from the first capture (s, 0.1-3600); then the node holds hold_s and exits.
    duration_s: 60.0
    # How long the node stays after the last capture (s, 0-600).
    hold_s: 3.0
    # Weed density over the bed (weeds/m², a Poisson count; 0-1000).
    weeds_per_m2: 20.0
    # Crop rows along the bed, 0.15 m apart, centred on the view (0-5).
    crop_rows: 2
    # The light over the bed: sunny, overcast, rainy or night.
    lighting: overcast
    # Camera height above the ground (m, 0.15-1).
    height_m: 0.30
    # Camera pitch forward from straight down (rad, 0-0.5).
    tilt_rad: 0.0
    # Image size as a fraction of 1280x800 (0.05-1; 0.5: 640x400), intrinsics scaled with it.
    scale: 0.5
    # Capture rate (frames/s, 0.1-60).
    rate_hz: 10.0
    # Table 12's switching: a weed appears in the upstream half of the view this long after the first
    # capture (s); negative = none.
    switch_after_s: -1.0
    # The true laser unit's position in the left optical frame (m).
    laser_position: [0.06, 0.0, 0.0]
    # The true laser unit's axes in the left optical frame: xyz Euler angles (degrees) from the camera's.
    laser_rotation_deg: [0.0, 0.0, 0.0]
    # The laser device's own beam reports (weed_msgs/LaserBeam).
    beam_topic: /laser_sim/beam
    # Before the first capture, wait until every image and camera_info topic has this many subscribers
    # (and the counts have settled); 0 = start at once.
    wait_for_subscribers: 0
    # Longest wait for the subscribers (s); then the node starts anyway, with a warning.
    wait_timeout_s: 60.0
    # Pause after the subscribers are there, for the nodes behind them to connect among themselves (s).
    start_delay_s: 1.5
