localizer:
  ros__parameters:
    # YAML with the 4x4 camera-optical-to-laser transform; empty = the package's config/hand_eye.yaml.
    hand_eye_file: ''
    # Detections below this score are not localised.
    min_score: 0.0
    # A detection array holding more is dropped as malformed (the detector sends at most its
    # max_detections, up to 1000; localising takes about 1 ms a detection).
    max_detections: 1000
    depth:
      # Ground ring around a box, fraction of its larger side.
      ring_fraction: 0.25
      # Plant pixels stand at least this high above the local ground (m).
      min_height_m: 0.003
      # And this many ground-noise sigmas.
      height_sigmas: 3.0
      # Fewer plant pixels: a flat target, located on the ground plane.
      min_plant_pixels: 6
    tracking:
      # Largest distance (m) from a track's prediction to its next measurement.
      gate_m: 0.02
      # A track not seen for this long ends (s).
      max_unseen_s: 0.5
      # Position gain of the alpha-beta filter.
      alpha: 0.7
      # Velocity gain of the alpha-beta filter.
      beta: 0.3
      # Associate only targets of the same class.
      match_class: true
    # Diameter of the target spheres in weeds/markers (m).
    marker_scale_m: 0.01
    # Messages per input kept while waiting for the same stamp on the others.
    sync_queue_size: 4
