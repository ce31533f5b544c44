localizer:
  ros__parameters:
    # YAML with the 4x4 camera-optical-to-laser transform; empty = the package's config/hand_eye.yaml.
    hand_eye_file: ''
    # Weed detections below this score are not localised; crop detections are all kept (a doubtful
    # crop still makes its plant a crop, never a target).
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
      # Ground ring pixels this close to vegetation (by colour) are left out of the ground fit; -1
      # keeps them.
      vegetation_margin_px: 3
      # Added to a footprint radius measured from the plant's pixels (a crop's no-fire zone), for leaf
      # tips the vegetation mask misses and the aim point's error (m).
      footprint_pad_m: 0.005
    aim:
      # The detector's base keypoint is the aim point (its ray met with the local ground) from this
      # confidence on; below it, the plant pixels' centroid dropped onto the ground.
      min_keypoint_confidence: 0.5
      # Aim at the base keypoint where it is confident; false: always at the plant pixels' centroid
      # dropped onto the ground (the keypoints still tell touching plants apart).
      use_keypoint: true
    merge:
      # Detections (any classes) whose boxes overlap by this IoU are one plant: one target (the
      # highest score), or a crop if any of them is one.
      iou: 0.3
      # Or whose intersection covers this fraction of the smaller box.
      cover: 0.6
      # But two detections whose base keypoints are both confident (aim.min_keypoint_confidence)
      # are one plant only if their bases lie within this many times the smaller box's diagonal of
      # each other (two plants' overlapping boxes point at two bases); 0 = boxes alone decide.
      base_distance: 0.2
    tracking:
      # Largest distance (m) from a track's prediction to its next measurement.
      gate_m: 0.02
      # A track not seen for this long ends (s); longer than the time between two frames through the
      # pipeline (one at a time through the gate; RAFT-Stereo on a CPU takes seconds a frame), or each
      # frame's weeds become new tracks, which the laser shoots only once seen twice.
      max_unseen_s: 10.0
      # Position gain of the alpha-beta filter.
      alpha: 0.7
      # Velocity gain of the alpha-beta filter.
      beta: 0.3
      # Fastest a plant moves under the camera (m/s): a track seen once, with no velocity yet, gates its
      # next measurement within what this speed covers (at one frame a second, 50 mm/s is 50 mm a frame).
      max_speed_m_s: 0.15
      # Associate only targets of the same class (off: a weed is shot whatever its class, and a class
      # flipping between frames would start a new track, shot again and without velocity).
      match_class: false
      # Every target carries the bed's velocity (the median of the tracks' newest fitted velocities), not
      # its own track's, and tracks are associated with it: all plants ride on one bed, and one track's
      # velocity is noisy.
      shared_velocity: true
      # The bed's velocity is the median of this many newest fitted velocities of weed tracks (each frame
      # adds one per weed track measured three times or more; crops only until a weed is seen twice).
      bed_samples: 30
    # Diameter of the target spheres in weeds/markers (m).
    marker_scale_m: 0.01
    # Messages per input kept while waiting for the same stamp on the others.
    sync_queue_size: 4
