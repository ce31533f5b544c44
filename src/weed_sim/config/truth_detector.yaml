# The truth detector node (weed_sim truth_detector_node): the detector node's topics and message, made
# from the simulator's ground truth (the field trial's --detector truth).
truth_detector:
  ros__parameters:
    # How long an image waits for the truth of its stamp (and the first camera_info) before it is dropped (s, 0-60).
    truth_wait_s: 2.0
    # Most images waiting for their truth at a time; a newer one pushes the oldest out (dropped; 1-1000).
    max_pending_images: 10
    # Truth older than the newest stamp seen (image or truth) by this much is forgotten (s, 0.1-600).
    truth_keep_s: 5.0
