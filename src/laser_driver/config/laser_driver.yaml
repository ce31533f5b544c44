laser_driver:
  ros__parameters:
    # Serial device of the laser unit (a symlink such as /dev/serial/by-id/... survives re-plugging).
    port: /dev/ttyACM0
    # Serial speed (bit/s).
    baudrate: 115200
    # Wait for each reply before a retry (s).
    request_timeout_s: 0.2
    # Heartbeat and status poll period (s); must be well under the device's heartbeat timeout.
    heartbeat_period_s: 0.1
    # Lifecycle state to reach at start without a manager: unconfigured, inactive or active.
    start_state: unconfigured
    # Pointing unit: pan_tilt (two servos) or galvo (two mirrors).
    geometry: pan_tilt
    # Pan angle of the mechanical zero in the laser frame (rad).
    pan_offset: 0.0
    # Tilt angle of the mechanical zero in the laser frame (rad).
    tilt_offset: 0.0
    # pan_tilt: distance from the pan axis to the tilt axis along the beam (m).
    tilt_axis_offset_m: 0.0
    # galvo: distance between the two mirrors (m).
    mirror_separation_m: 0.01
    # Which target next: highest_score, nearest (least slew) or shortest_path (least total slew).
    policy: shortest_path
    # Laser on-time per target (s); the device caps it at its own maximum.
    dwell_s: 0.2
    # Aim a moving target where it will be when the shot starts.
    predict: true
    # With predict: the beam follows a moving target through the shot (the unit's SWEEP command:
    # constant axis rates, from where the plant is as the shot starts to where it is as it ends); off,
    # or on a unit without SWEEP, the beam holds still at the middle of the shot.
    sweep: true
    # Give up a target whose axes have not settled in this time (s).
    settle_timeout_s: 0.5
    # Target data older than this disarms the laser (s).
    stale_after_s: 0.5
    # Never fire while the beam's ground point is closer than this to a crop's footprint (its radius
    # around its position), the crops moving with the bed over the shot (m); 0 still spares the footprint.
    crop_margin_m: 0.02
    # A target this close (m) to where an earlier shot was aimed (moved on with its velocity) counts as
    # shot: a plant whose track breaks up (a crop taken for a weed now and then) is not shot again and again.
    min_shot_spacing_m: 0.015
    # Every sighting of a crop within this time (s) keeps the beam away, each predicted from its own
    # frame: a crop the detector misses in one frame is still there, and one whose estimated place or
    # extent wanders is kept clear of wherever it was seen.
    crop_memory_s: 2.0
    # Consecutive target frames a track must be in before it is shot: a track seen once has no velocity
    # yet, and a plant's first sightings come as it enters the view, where its aim point is the least sure.
    min_sightings: 3
    # Longest wait between reconnection attempts (s).
    reconnect_max_s: 4.0
    # Longest beam pulse ~/calibration_beam grants in calibrating mode (s): the shortest that still spans
    # a camera frame is the safest.
    calibration_pulse_max_s: 0.3
