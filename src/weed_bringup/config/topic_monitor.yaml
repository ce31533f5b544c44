topic_monitor:
  ros__parameters:
    # Monitor the topics whose names match this regular expression (/camera: what the source
    # publishes; /stereo: what the frame gate admitted).
    topic_regex: '^/(camera|stereo|weeds|detections|laser|ground_truth)'
    # Seconds between printed reports.
    report_period: 2.0
